"""The LeRobot importer on small data sets this test writes in LeRobot's v2.1 layout (a parquet
file per episode, tasks.jsonl) and v3.0 layout (episodes concatenated in one file,
tasks.parquet), as LeRobot's own writer lays them out."""

import json

import numpy as np
import pandas as pd
import pytest

from motion.data.capture import CaptureError
from motion.importers import lerobot
from motion.models.datasets import load_dataset

FPS = 20
TASKS = ["pick the cube", "push the cube left"]
JOINTS = ["shoulder_pan", "shoulder_lift", "elbow_flex", "gripper"]


def episode_frames(index: int, n_frames: int) -> pd.DataFrame:
    """One episode as LeRobot stores its frames: list-valued features and the index columns."""
    t = np.arange(n_frames) / FPS
    state = np.column_stack([np.sin(t + index), np.cos(t), t * index, np.full(n_frames, 0.5)])
    return pd.DataFrame(
        {
            "observation.state": list(state.astype(np.float32)),
            "action": list((state[:, :2] * 2).astype(np.float32)),
            "timestamp": t.astype(np.float32),
            "frame_index": np.arange(n_frames),
            "episode_index": index,
            "index": np.arange(n_frames) + 1000 * index,
            "task_index": index % 2,
        }
    )


def info(version: str, data_path: str) -> dict:
    return {
        "codebase_version": version,
        "robot_type": "so100",
        "fps": FPS,
        "data_path": data_path,
        "features": {
            "observation.state": {"dtype": "float32", "shape": [4], "names": JOINTS},
            "action": {"dtype": "float32", "shape": [2], "names": {"motors": ["pan", "lift"]}},
            "observation.images.top": {"dtype": "video", "shape": [3, 96, 96], "names": None},
            "timestamp": {"dtype": "float32", "shape": [1], "names": None},
            "frame_index": {"dtype": "int64", "shape": [1], "names": None},
            "episode_index": {"dtype": "int64", "shape": [1], "names": None},
            "index": {"dtype": "int64", "shape": [1], "names": None},
            "task_index": {"dtype": "int64", "shape": [1], "names": None},
        },
    }


LENGTHS = [30, 25, 41]


def write_v21(root):
    (root / "meta").mkdir(parents=True)
    path = "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet"
    (root / "meta" / "info.json").write_text(json.dumps(info("v2.1", path)))
    (root / "meta" / "tasks.jsonl").write_text(
        "".join(json.dumps({"task_index": k, "task": t}) + "\n" for k, t in enumerate(TASKS))
    )
    for index, n in enumerate(LENGTHS):
        file = root / path.format(episode_chunk=0, episode_index=index)
        file.parent.mkdir(parents=True, exist_ok=True)
        episode_frames(index, n).to_parquet(file)
    return root


def write_v30(root):
    (root / "meta").mkdir(parents=True)
    path = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
    (root / "meta" / "info.json").write_text(json.dumps(info("v3.0", path)))
    tasks = pd.DataFrame({"task_index": range(len(TASKS))}, index=pd.Index(TASKS, name="task"))
    tasks.to_parquet(root / "meta" / "tasks.parquet")
    frames = pd.concat([episode_frames(i, n) for i, n in enumerate(LENGTHS)], ignore_index=True)
    file = root / path.format(chunk_index=0, file_index=0)
    file.parent.mkdir(parents=True)
    frames.to_parquet(file)
    return root


@pytest.mark.parametrize("write", [write_v21, write_v30], ids=["v2.1", "v3.0"])
def test_one_recording_per_episode_with_names_fps_and_task_labels(tmp_path, write):
    root = write(tmp_path / "so100_pick")
    assert lerobot.import_lerobot(root, tmp_path / "out", task_labels=True) == 3
    data = load_dataset(tmp_path / "out")
    assert data.presegmented and data.channels == tuple(JOINTS)
    assert [r.recording_id for r in data.recordings] == [f"episode_{k:06d}" for k in range(3)]
    assert [r.n_frames for r in data.recordings] == LENGTHS
    assert [label.label for label in data.labels] == [TASKS[0], TASKS[1], TASKS[0]]
    second = data.recording("episode_000001")
    np.testing.assert_allclose(second.times, np.arange(25) / FPS, atol=1e-6)
    expected = np.stack(episode_frames(1, 25)["observation.state"].to_list())
    np.testing.assert_allclose(second.values, expected, atol=1e-6)


def test_several_columns_are_prefixed_and_v20_style_names_are_read(tmp_path):
    root = write_v30(tmp_path / "set")
    lerobot.import_lerobot(root, tmp_path / "out", columns=["observation.state", "action"])
    data = load_dataset(tmp_path / "out")
    assert data.channels == (
        *(f"observation.state.{j}" for j in JOINTS),
        "action.pan",
        "action.lift",
    )
    assert not data.labels


def test_what_is_not_supported_is_one_line_naming_it(tmp_path, capsys):
    root = write_v21(tmp_path / "set")
    with pytest.raises(CaptureError, match="'observation.images.top' is video, not numbers"):
        lerobot.import_lerobot(root, tmp_path / "out", columns=["observation.images.top"])
    with pytest.raises(CaptureError, match="no feature 'observation.velocity'"):
        lerobot.import_lerobot(root, tmp_path / "out", columns=["observation.velocity"])

    old = tmp_path / "old"
    (old / "meta").mkdir(parents=True)
    (old / "meta" / "info.json").write_text(json.dumps({"codebase_version": "v1.6", "fps": 10}))
    thirty = write_v21(tmp_path / "thirty")
    info = json.loads((thirty / "meta" / "info.json").read_text())
    (thirty / "meta" / "info.json").write_text(json.dumps({**info, "fps": "thirty"}))
    broken = write_v21(tmp_path / "broken")
    (broken / "data" / "chunk-000" / "episode_000001.parquet").write_bytes(b"PAR1 not really")
    cases = {
        old: "codebase_version v1.6; supported: v2.0, v2.1, v3.0",
        thirty: "'fps' must be a number of frames per second in (0, 100000], got 'thirty'",
        broken: "episode_000001.parquet: not a readable parquet file",
        tmp_path / "nothing": "no such folder",
        tmp_path: "meta/info.json: missing; not a LeRobot data set",
    }
    for dataset, message in cases.items():
        assert lerobot.main([str(tmp_path / "out"), str(dataset)]) == 1
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and message in err, err
    assert not (tmp_path / "out").exists()

"""The committed block-stacking data set is exactly what the seeded generator writes."""

import filecmp
from collections import Counter

import numpy as np

from motion.data.blocks import DEFAULT_PREFERENCE, main, write_blocks
from motion.models.datasets import load_dataset


def test_committed_files_equal_a_fresh_generation(tmp_path, blocks_path):
    write_blocks(tmp_path / "blocks")
    names = sorted(p.name for p in (blocks_path / "recordings").iterdir())
    assert len(names) == 24
    same, different, missing = filecmp.cmpfiles(
        blocks_path / "recordings", tmp_path / "blocks" / "recordings", names, shallow=False
    )
    assert different == [] and missing == []
    for name in ("labels.csv", "dataset.toml"):
        assert (blocks_path / name).read_text() == (tmp_path / "blocks" / name).read_text()


def test_four_motion_types_six_each(blocks):
    counts = {}
    for label in blocks.labels:
        counts[label.label] = counts.get(label.label, 0) + 1
    assert counts == {"LR": 6, "LRt": 6, "RL": 6, "RLt": 6}
    assert float(blocks.defaults["dmp"]["preference"]) == DEFAULT_PREFERENCE


def test_moves_go_the_labelled_way(blocks):
    for label in blocks.labels:
        values = blocks.recording(label.recording_id).values
        y_start, y_end = values[:5, 0].mean(), values[-5:, 0].mean()
        z_start, z_end = values[:5, 1].mean(), values[-5:, 1].mean()
        assert (y_end > y_start) == label.label.startswith("LR")
        assert (z_end - z_start > 0.03) == label.label.endswith("t")  # on top: 5 cm higher


def test_copies_make_a_bigger_data_set_with_unique_ids_whose_first_copy_is_the_data_set(
    tmp_path, blocks
):
    out = tmp_path / "blocks_x3"
    assert main([str(out), "--copies", "3"]) == 0
    dataset = load_dataset(out)
    ids = [r.recording_id for r in dataset.recordings]
    assert len(ids) == len(set(ids)) == 3 * 24
    labels = {lab.recording_id: lab.label for lab in dataset.labels}
    assert set(labels) == set(ids)
    assert Counter(labels.values()) == {"LR": 18, "LRt": 18, "RL": 18, "RLt": 18}
    first = {r.recording_id.removeprefix("c0001-"): r for r in dataset.recordings[:24]}
    for recording in blocks.recordings:  # copy 1 is drawn with the data set's own seed
        np.testing.assert_allclose(first[recording.recording_id].values, recording.values)
    second = next(r for r in dataset.recordings if r.recording_id == "c0002-rec01")
    assert not np.allclose(second.values[:5], first["rec01"].values[:5])  # another seed
    assert "--copies 3" in (out / "dataset.toml").read_text()

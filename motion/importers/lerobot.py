"""LeRobot data sets (the Hugging Face robot-learning layout) into a capture-format data set.

One recording per episode (``episode_000007``), pre-segmented: an episode is one
demonstration. The channels are the chosen feature columns (default ``observation.state``),
named by the feature's ``names`` in ``meta/info.json`` (``<column>_<k>`` when it has none, and
``<column>.<name>`` when several columns are chosen); the frame times come from the
``timestamp`` column, else from ``fps``. ``--task-labels`` writes each episode's task text as
its label.

Supported layouts (read from LeRobot's own code, ``lerobot/datasets/utils.py``), without
LeRobot or torch installed, by pandas and pyarrow:

- **v2.0 / v2.1**: ``data/chunk-XXX/episode_XXXXXX.parquet`` (one file per episode) and the
  tasks in ``meta/tasks.jsonl`` (``{"task_index": 0, "task": "..."}`` per line);
- **v3.0**: ``data/chunk-XXX/file-XXX.parquet`` (several episodes per file, told apart by the
  ``episode_index`` column) and the tasks in ``meta/tasks.parquet`` (the task text as the
  index, a ``task_index`` column).

Older layouts (v1.x, Hugging Face ``datasets`` arrow files) are refused with their version.
Image and video features are not motion channels and are refused if asked for.

    python -m motion.importers.lerobot OUT_FOLDER DATASET_DIR [--columns observation.state]
        [--task-labels]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq

from motion.data.capture import MAX_FPS, CaptureError, LabelledInterval, Recording, is_frame_rate
from motion.importers import run_import, write_imported

SUPPORTED_VERSIONS = ("v2.0", "v2.1", "v3.0")
NUMERIC_DTYPES = ("float16", "float32", "float64", "int8", "int16", "int32", "int64", "uint8")


def read_info(dataset_dir: Path) -> dict:
    """``meta/info.json`` of a LeRobot data set, checked for a supported version."""
    dataset_dir = Path(dataset_dir)
    if not dataset_dir.is_dir():
        raise CaptureError(f"{dataset_dir}: no such folder (expected a LeRobot data set)")
    info_path = dataset_dir / "meta" / "info.json"
    if not info_path.is_file():
        raise CaptureError(f"{info_path}: missing; not a LeRobot data set (v2.0 or later)")
    try:
        info = json.loads(info_path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise CaptureError(f"{info_path}: not valid JSON ({error})") from None
    version = str(info.get("codebase_version", "?"))
    if version not in SUPPORTED_VERSIONS:
        raise CaptureError(
            f"{info_path}: codebase_version {version}; supported: {', '.join(SUPPORTED_VERSIONS)}"
            " (convert older data sets with LeRobot's conversion scripts)"
        )
    if not isinstance(info.get("features"), dict) or not info.get("fps"):
        raise CaptureError(f"{info_path}: needs 'features' and 'fps'")
    fps = info["fps"]
    if not is_frame_rate(fps):
        raise CaptureError(
            f"{info_path}: 'fps' must be a number of frames per second in (0, {MAX_FPS:g}], "
            f"got {fps!r}"
        )
    return info


def channel_names(info: dict, columns: list[str], info_path: Path) -> list[str]:
    """The channel names of the chosen feature columns, from their ``names``."""
    features = info["features"]
    numeric = sorted(k for k, f in features.items() if f.get("dtype") in NUMERIC_DTYPES)
    result = []
    for column in columns:
        if column not in features:
            raise CaptureError(f"{info_path}: no feature {column!r}; numeric ones: {numeric}")
        feature = features[column]
        if feature.get("dtype") not in NUMERIC_DTYPES:
            raise CaptureError(
                f"{info_path}: feature {column!r} is {feature.get('dtype')}, not numbers; "
                f"numeric ones: {numeric}"
            )
        width = int(np.prod(feature.get("shape") or [1]))
        names = feature.get("names")
        if isinstance(names, dict):  # v2.0: {"motors": [...]}
            names = next(iter(names.values()), None)
        if not (isinstance(names, list) and len(names) == width and len(set(names)) == width):
            names = [f"{column}_{k}" for k in range(width)]
        elif len(columns) > 1:
            names = [f"{column}.{name}" for name in names]
        result.extend(str(name) for name in names)
    if len(set(result)) != len(result):
        raise CaptureError(f"{info_path}: channel names repeat across {columns}: {result}")
    return result


def read_tasks(dataset_dir: Path) -> dict[int, str]:
    """task_index -> task text, from ``meta/tasks.parquet`` (v3) or ``meta/tasks.jsonl`` (v2)."""
    meta = Path(dataset_dir) / "meta"
    if (meta / "tasks.parquet").is_file():
        tasks = _read_parquet(meta / "tasks.parquet", None)
        if "task_index" not in tasks.columns:
            raise CaptureError(f"{meta / 'tasks.parquet'}: no task_index column")
        texts = tasks["task"] if "task" in tasks.columns else tasks.index
        return {int(i): str(t) for i, t in zip(tasks["task_index"], texts, strict=True)}
    if (meta / "tasks.jsonl").is_file():
        tasks = {}
        lines = (meta / "tasks.jsonl").read_text().splitlines()
        for number, line in enumerate(lines, 1):
            if line.strip():
                try:
                    item = json.loads(line)
                    tasks[int(item["task_index"])] = str(item["task"])
                except (json.JSONDecodeError, KeyError, TypeError, ValueError):
                    raise CaptureError(
                        f"{meta / 'tasks.jsonl'}:{number}: expected "
                        '{"task_index": N, "task": "..."}'
                    ) from None
        return tasks
    raise CaptureError(f"{meta}: --task-labels, but there is no tasks.parquet or tasks.jsonl")


def _read_parquet(path: Path, columns: list[str] | None) -> pd.DataFrame:
    try:
        return pd.read_parquet(path, columns=columns)
    except Exception as error:  # noqa: BLE001 - pyarrow's ArrowInvalid, KeyError, OSError ...
        first_line = str(error).strip().splitlines()[0] if str(error).strip() else ""
        raise CaptureError(f"{path}: not a readable parquet file ({first_line})") from None


def read_episodes(
    dataset_dir: Path, columns: list[str], info: dict
) -> dict[int, tuple[np.ndarray, np.ndarray, int | None, Path]]:
    """episode_index -> (times (T,) s, values (T, C), task_index or None, file)."""
    files = sorted((Path(dataset_dir) / "data").glob("**/*.parquet"))
    if not files:
        raise CaptureError(f"{Path(dataset_dir) / 'data'}: no parquet files")
    fps = float(info["fps"])
    episodes = {}
    for path in files:
        present = _parquet_columns(path)
        missing = [c for c in [*columns, "episode_index"] if c not in present]
        if missing:
            raise CaptureError(f"{path}: no column(s) {missing}")
        extra = [c for c in ("timestamp", "frame_index", "task_index") if c in present]
        table = _read_parquet(path, [*columns, "episode_index", *extra])
        for episode, rows in table.groupby("episode_index", sort=True):
            if "frame_index" in rows.columns:
                rows = rows.sort_values("frame_index")
            where = f"{path}: episode {int(episode)}"
            values = np.column_stack([_column_values(rows[c], where, c) for c in columns])
            if "timestamp" in rows.columns:
                times = rows["timestamp"].to_numpy(dtype=float)
                times = times - times[0]
            else:
                times = np.arange(len(rows)) / fps
            if len(times) > 1 and not np.all(np.diff(times) > 0):
                raise CaptureError(f"{where}: timestamps do not increase")
            if not np.isfinite(values).all():
                raise CaptureError(f"{where}: NaN/Inf values in {columns}")
            task = int(rows["task_index"].iloc[0]) if "task_index" in rows.columns else None
            if int(episode) in episodes:
                raise CaptureError(f"{where}: the episode is also in {episodes[int(episode)][3]}")
            episodes[int(episode)] = (times, values, task, path)
    return episodes


def _parquet_columns(path: Path) -> list[str]:
    try:
        return list(pq.read_schema(path).names)
    except Exception as error:  # noqa: BLE001 - pyarrow raises ArrowInvalid, OSError ...
        first_line = str(error).strip().splitlines()[0] if str(error).strip() else ""
        raise CaptureError(f"{path}: not a readable parquet file ({first_line})") from None


def _column_values(series: pd.Series, where: str, column: str) -> np.ndarray:
    """A feature column (scalars or equal-length lists per frame) as (T, k) floats."""
    first = series.iloc[0]
    if np.ndim(first) == 0:
        return series.to_numpy(dtype=float)[:, None]
    try:
        return np.stack([np.asarray(v, dtype=float).ravel() for v in series])
    except ValueError:
        raise CaptureError(f"{where}: column {column!r} has rows of different lengths") from None


def import_lerobot(
    dataset_dir: Path,
    out: Path,
    *,
    columns: list[str] | None = None,
    task_labels: bool = False,
) -> int:
    """Write the episodes of a LeRobot data set as data set ``out``; returns the count."""
    dataset_dir = Path(dataset_dir)
    info = read_info(dataset_dir)
    columns = columns or ["observation.state"]
    names = channel_names(info, columns, dataset_dir / "meta" / "info.json")
    episodes = read_episodes(dataset_dir, columns, info)
    tasks = read_tasks(dataset_dir) if task_labels else {}
    recordings, labels, sources = [], [], []
    for index, (times, values, task, path) in sorted(episodes.items()):
        if values.shape[1] != len(names):
            raise CaptureError(
                f"{path}: episode {index} has {values.shape[1]} values per frame, meta/info.json "
                f"declares {len(names)} for {columns}"
            )
        if len(times) < 2:
            raise CaptureError(f"{path}: episode {index} has one frame; a motion needs two")
        recording_id = f"episode_{index:06d}"
        recordings.append(Recording(recording_id, tuple(names), times, values))
        sources.append(path)
        if task_labels:
            if task not in tasks:
                raise CaptureError(f"{path}: episode {index}'s task_index {task} is not a task")
            labels.append(LabelledInterval(recording_id, tasks[task]))
    settings = (
        f'description = "imported from the LeRobot data set {dataset_dir.name} '
        f'({info["codebase_version"]}): {", ".join(columns)}"\n'
        'source = "python -m motion.importers.lerobot"\n'
        f"fps = {float(info['fps']):g}\npresegmented = true\n"
    )
    write_imported(out, recordings, settings, sources=sources, labels=labels or None)
    return len(recordings)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description="Import a LeRobot data set (one recording per episode)."
    )
    parser.add_argument("out", type=Path, help="data-set folder to write, e.g. data/so100")
    parser.add_argument("dataset", type=Path, help="the LeRobot data set's folder (holds meta/)")
    parser.add_argument(
        "--columns",
        default="observation.state",
        help="comma-separated feature columns (default observation.state)",
    )
    parser.add_argument("--task-labels", action="store_true", help="label episodes by task text")
    args = parser.parse_args(argv)
    return run_import(
        lambda: import_lerobot(
            args.dataset,
            args.out,
            columns=[c.strip() for c in args.columns.split(",") if c.strip()],
            task_labels=args.task_labels,
        ),
        args.out,
    )


if __name__ == "__main__":
    sys.exit(main())

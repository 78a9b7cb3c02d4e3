"""A data set folder as the pipeline loads it: the capture format's files
(:mod:`motion.data.capture` reads each one) and the ``dataset.toml`` ``[defaults]`` tables, checked
against the settings of the registered models (:mod:`motion.models`).

Above the registry in the import order: loading a data set checks ``[defaults.<model>]`` for
every registered model, so it imports them (and their libraries).
"""

from __future__ import annotations

import difflib
import tomllib
from collections.abc import Mapping
from pathlib import Path

from motion.data.capture import (
    MAX_FPS,
    CaptureError,
    Dataset,
    check_inside,
    dataset_name_problem,
    names,
    read_labels,
    read_recording_csv,
    read_text,
)
from motion.models import MODEL_IDS, MOTION_MODELS
from motion.settings import CaptureSettings, SegmentationSettings, Settings


def load_dataset(path: Path) -> Dataset:
    """Load and validate the data set in a folder (the capture format: README.md, "Bring your
    own recordings").

    Parameters
    ----------
    path : pathlib.Path
        The data set's folder: ``recordings/*.csv``, optionally ``labels.csv`` and
        ``dataset.toml``.

    Returns
    -------
    Dataset
        Its recordings (all with the same channels), labels, frame rate, units and
        ``[defaults]``, checked against the registered models' settings.

    Raises
    ------
    CaptureError
        Naming the file and the place of the first problem found.
    """
    path = Path(path)
    if not path.is_dir():
        raise CaptureError(f"{path}: data set folder does not exist")
    if problem := dataset_name_problem(path.name):
        raise CaptureError(f"{path}: {problem}")
    settings = _read_settings(path / "dataset.toml")
    fps = settings.get("fps")
    recording_files = sorted((path / "recordings").glob("*.csv"))
    if not recording_files:
        raise CaptureError(f"{path / 'recordings'}: no <recording_id>.csv files found")
    for file in [*recording_files, path / "labels.csv", path / "dataset.toml"]:
        check_inside(file, path)
    recordings = tuple(read_recording_csv(f, fps) for f in recording_files)

    first = recordings[0]
    for recording in recordings[1:]:
        if recording.channels != first.channels:
            raise CaptureError(
                f"{path / 'recordings' / (recording.recording_id + '.csv')}: channels "
                f"{names(recording.channels)} differ from {names(first.channels)} in "
                f"{first.recording_id}.csv; all recordings of a data set need the same channels"
            )
    labels = read_labels(path / "labels.csv", {r.recording_id for r in recordings})
    return Dataset(
        name=path.name,
        path=path,
        recordings=recordings,
        labels=labels,
        fps=fps,
        units=settings.get("units"),
        presegmented=bool(settings.get("presegmented", False)),
        defaults=dict(settings.get("defaults", {})),
        description=str(settings.get("description", "")),
    )


MAX_TEXT = 10_000  # characters of a dataset.toml text (description, source, units)


def _read_settings(toml_path: Path) -> dict:
    if not toml_path.exists():
        return {}
    try:
        settings = tomllib.loads(read_text(toml_path))
    except tomllib.TOMLDecodeError as error:
        raise CaptureError(f"{toml_path}: not valid TOML: {error}") from error
    known = {"fps", "units", "presegmented", "defaults", "description", "source", "models"}
    unknown = sorted(set(settings) - known)
    if unknown:
        raise CaptureError(f"{toml_path}: unknown setting(s) {unknown}; known: {sorted(known)}")
    if "fps" in settings:
        fps = settings["fps"]
        if not isinstance(fps, int | float) or isinstance(fps, bool) or not fps > 0:
            raise CaptureError(f"{toml_path}: fps must be a positive number, got {fps!r}")
        if not fps <= MAX_FPS:
            raise CaptureError(
                f"{toml_path}: fps = {fps!r} is above {MAX_FPS:g} frames per second; "
                "is it a frame period or a sample count? (fps is frames per second)"
            )
        settings["fps"] = float(fps)
    if "presegmented" in settings and not isinstance(settings["presegmented"], bool):
        raise CaptureError(f"{toml_path}: presegmented must be true or false")
    for name in ("description", "source", "units"):
        text = settings.get(name, "")
        if not isinstance(text, str):
            raise CaptureError(f"{toml_path}: {name} must be text, got {text!r}")
        if len(text) > MAX_TEXT:  # it travels into metadata, event logs, MLflow and the report
            raise CaptureError(
                f"{toml_path}: {name} is {len(text):,} characters, at most {MAX_TEXT:,}; put "
                "longer notes in a README beside dataset.toml"
            )
    if "models" in settings:
        _check_models(toml_path, settings["models"])
    if not isinstance(settings.get("defaults", {}), dict):
        raise CaptureError(f"{toml_path}: [defaults] must be a table")
    _check_defaults(toml_path, settings.get("defaults", {}))
    return settings


def _check_models(toml_path: Path, models) -> None:
    """``models = ["dmp", "hmm"]``: a non-empty list of registered model ids."""
    if not isinstance(models, list) or not models or not all(isinstance(m, str) for m in models):
        raise CaptureError(
            f'{toml_path}: models must be a list of model ids, e.g. models = ["dmp", '
            f'"hmm"]; got {models!r} (the models are {", ".join(MODEL_IDS)})'
        )
    unknown = [m for m in models if m not in MODEL_IDS]
    if unknown:
        raise CaptureError(
            f"{toml_path}: models: unknown model(s) {unknown}; the models are "
            f"{', '.join(MODEL_IDS)}"
        )


def dataset_models(path: Path) -> tuple[str, ...] | None:
    """The ``models = [...]`` of the data set folder ``path``'s ``dataset.toml`` (which motion
    models its runs materialize), None when it names none; CaptureError for a bad file."""
    models = _read_settings(Path(path) / "dataset.toml").get("models")
    return None if models is None else tuple(models)


def _check_defaults(toml_path: Path, defaults: dict) -> None:
    """Refuse a ``[defaults]`` key no setting has (a misspelling) or a value its setting
    refuses, naming the file, the table and the key (see :mod:`motion.settings`)."""
    problems = check_dataset_defaults(defaults)
    if problems:
        raise CaptureError(f"{toml_path}: " + "; ".join(problems))


# What each dataset.toml table can set: [defaults] applies to every branch, [defaults.<model>]
# to one model's branch only (it wins over [defaults] there). Built from the model registry.


def dataset_tables() -> dict[str, tuple[type[Settings], ...]]:
    """Table name -> the settings classes whose fields it takes: ``defaults.<model>`` per
    registered model, and ``defaults`` all of them plus the capture check and the
    segmentation."""
    tables = {f"defaults.{m.id}": m.settings_classes for m in MOTION_MODELS}
    tables["defaults"] = (
        CaptureSettings,
        SegmentationSettings,
        *dict.fromkeys(c for table in tables.values() for c in table),
    )
    return tables


def model_tables() -> tuple[str, ...]:
    """The ``[defaults.<model>]`` sub-tables a ``dataset.toml`` may have: the model ids."""
    return MODEL_IDS


def dataset_keys(table: str) -> list[str]:
    """The keys a ``dataset.toml`` table takes, sorted."""
    return sorted({name for cls in dataset_tables()[table] for name in cls.names()})


def check_dataset_defaults(defaults: Mapping) -> list[str]:
    """Problems with a ``dataset.toml`` ``[defaults]`` table (empty if none), each naming the
    table and the key: a key no setting of that table has (with the closest name), or a value
    a setting of that name refuses."""
    models = model_tables()
    tables = {"defaults": {k: v for k, v in defaults.items() if k not in models}}
    problems = []
    for model in models:
        if model in defaults:
            if not isinstance(defaults[model], Mapping):
                problems.append(f"[defaults.{model}] must be a table")
                continue
            tables[f"defaults.{model}"] = defaults[model]
    for table, values in tables.items():
        keys = dataset_keys(table)
        for key, value in values.items():
            owners = [cls for cls in dataset_tables()[table] if key in cls.names()]
            if not owners:
                close = difflib.get_close_matches(key, keys, n=1)
                hint = f" (did you mean {close[0]!r}?)" if close else ""
                problems.append(
                    f"[{table}] {key} = {value!r} is not a setting{hint}; [{table}] takes {keys}"
                )
            for cls in owners:
                try:
                    cls.checked(key, value)
                except ValueError as error:
                    problems.append(f"[{table}] {key} {error}")
                    break
    return problems

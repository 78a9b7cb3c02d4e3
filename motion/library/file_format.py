"""The library file (``FORMAT``, version ``FORMAT_VERSION``): one UTF-8 JSON object, arrays
as nested lists of numbers (floats round-trip exactly), no pickles; documented field by field
in :func:`to_json_dict`; every value checked on loading (:func:`check_library`)."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np

from motion.data.standardise import Standardiser
from motion.library.types import (
    LibraryEntry,
    LibraryError,
    LibrarySettings,
    MotionLibrary,
    distance_models,
)
from motion.models import MODEL_BY_ID
from motion.models.dmp.primitive import DMP
from motion.models.hmm.gaussian_hmm import HMM
from motion.settings import (
    DMPSettings,
    HMMSettings,
    SegmentationSettings,
)

FORMAT = "motion-library"
FORMAT_VERSION = 2  # 2: entries' "representations" by model, "model_settings", "fusion"


def save_library(library: MotionLibrary, path: Path) -> Path:
    """Write a library file (JSON, see :func:`to_json_dict`), atomically.

    Parameters
    ----------
    library : MotionLibrary
        The library.
    path : pathlib.Path
        The file; its folder is created. A reader never sees half a file.

    Returns
    -------
    pathlib.Path
        ``path``.

    Raises
    ------
    OSError
        Naming the file when it cannot be written (nothing half-written is left).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = path.with_suffix(path.suffix + ".tmp")
    try:
        temporary.write_text(json.dumps(to_json_dict(library), indent=1))
        temporary.replace(path)  # a reader never sees half a file
    except OSError as error:  # e.g. a full disk: no half-written file is left behind
        temporary.unlink(missing_ok=True)
        raise OSError(
            error.errno, f"{path}: library not written ({error.strerror or error})"
        ) from error
    return path


def load_library(path: Path) -> MotionLibrary:
    """Read a library file written by :func:`save_library`.

    Parameters
    ----------
    path : pathlib.Path
        The library file.

    Returns
    -------
    MotionLibrary
        The library, checked (:func:`check_library`).

    Raises
    ------
    LibraryError
        One line naming the file, the entry and the field: not a library, another format
        version, or a value that would give wrong answers.
    """
    path = Path(path)
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise LibraryError(f"{path}: no such library file") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as error:
        raise LibraryError(f"{path}: not a motion library (not JSON: {error})") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise LibraryError(f'{path}: not a motion library (no "format": "{FORMAT}")')
    version = data.get("format_version")
    if isinstance(version, bool) or not isinstance(version, int):
        raise LibraryError(
            f"{path}: format_version must be a whole number such as {FORMAT_VERSION}, got "
            f"{version!r} ({type(version).__name__})"
        )
    if version not in (1, FORMAT_VERSION):
        raise LibraryError(
            f"{path}: library format version {data.get('format_version')}; this motion package "
            f"reads version {FORMAT_VERSION} (rebuild the library with this version)"
        )
    try:
        library = from_json_dict(data)
    except (KeyError, TypeError, ValueError) as error:
        raise LibraryError(
            f"{path}: damaged library file ({type(error).__name__}: {error})"
        ) from None
    except LibraryError as error:
        raise LibraryError(f"{path}: {error}") from None
    try:
        check_library(library)
    except LibraryError as error:
        raise LibraryError(f"{path}: {error}") from None
    return library


def _finite(values, where: str, *, positive: bool = False, non_negative: bool = False):
    values = np.asarray(values, dtype=float)
    if values.size == 0:
        raise LibraryError(f"{where}: empty")
    if not np.all(np.isfinite(values)):
        raise LibraryError(f"{where}: holds NaN or infinity")
    if positive and not np.all(values > 0):
        raise LibraryError(f"{where}: must be > 0, holds {values.min():g}")
    if non_negative and not np.all(values >= 0):
        raise LibraryError(f"{where}: must be >= 0, holds {values.min():g}")


def check_library(library: MotionLibrary) -> None:
    """Refuse a library that would give wrong answers silently.

    Every number finite and in range (features, DMP weights, start and goal, tau > 0, spreads
    finite, thresholds >= 0, the standardiser's scales > 0), every array's shape the one the
    entry's model and settings give, HMM probabilities in [0, 1] with rows summing to 1, at
    least one entry, clusters numbered 0..K-1, each exemplar among its members, no segment in
    two clusters.

    Parameters
    ----------
    library : MotionLibrary
        The library to check.

    Raises
    ------
    LibraryError
        Naming the entry and the field (the caller adds the file).
    """
    s = library.settings
    channels = len(s.channels)
    if channels == 0 or len(set(s.channels)) != channels:
        raise LibraryError(f"settings.channels: {list(s.channels)} (none, or a name twice)")
    _finite(s.generation_ridge, "settings.generation_ridge", non_negative=True)
    _finite(s.novelty_factor, "settings.novelty_factor", positive=True)
    if s.fps is not None:
        _finite(s.fps, "settings.fps", positive=True)
    if s.standardiser is not None:
        _finite(s.standardiser.mean, "settings.standardiser.mean")
        _finite(s.standardiser.scale, "settings.standardiser.scale", positive=True)
        for name in ("mean", "scale"):
            if np.shape(getattr(s.standardiser, name)) != (channels,):
                raise LibraryError(
                    f"settings.standardiser.{name}: shape {np.shape(getattr(s.standardiser, name))}"
                    f", the library has {channels} channels"
                )
    for model in distance_models(s.model):
        if model.library_transform is not None and model.id not in s.transforms:
            raise LibraryError(f"settings.transforms.{model.id}: missing (the model needs it)")
    for model, transform in s.transforms.items():
        check = MODEL_BY_ID[model].library_transform.check
        if check is not None:
            try:
                check(transform, s)
            except ValueError as error:
                raise LibraryError(f"settings.transforms.{model}: {error}") from None
    for model, quantiles in s.fusion.items():
        _finite(quantiles, f"settings.fusion.{model}")  # eq. (4) can dip below 0 by noise
    if not library.entries:
        raise LibraryError("no entries: a library needs at least one cluster")
    seen: dict[str, int] = {}
    for number, e in enumerate(library.entries):
        where = f"entry {number} (cluster {e.cluster})"
        if e.cluster != number:
            raise LibraryError(f"{where}: cluster numbers must run 0..{len(library.entries) - 1}")
        if not e.members or e.exemplar not in e.members:
            raise LibraryError(f"{where}: exemplar {e.exemplar!r} is not among its members")
        for member in e.members:
            if member in seen:
                raise LibraryError(f"{where}: member {member!r} is also in cluster {seen[member]}")
            seen[member] = e.cluster
        for model, value in e.representations.items():
            _finite(value, f"{where}: representations.{model}")
            shape = MODEL_BY_ID[model].recognition.shape if model in MODEL_BY_ID else None
            if shape is not None and np.shape(value) != tuple(shape(s)):
                raise LibraryError(
                    f"{where}: representations.{model} has shape {np.shape(value)}, the "
                    f"library's settings give {tuple(shape(s))}"
                )
        d = e.dmp
        if np.shape(d.weights) != (channels, s.dmp.n_basis):
            raise LibraryError(
                f"{where}: dmp.weights has shape {np.shape(d.weights)}, the settings say "
                f"({channels}, {s.dmp.n_basis})"
            )
        _finite(d.weights, f"{where}: dmp.weights")
        for name in ("y0", "goal"):
            if np.size(getattr(d, name)) != channels:
                raise LibraryError(f"{where}: dmp.{name} needs {channels} value(s)")
            _finite(getattr(d, name), f"{where}: dmp.{name}")
        for name in ("tau", "duration", "dt"):
            _finite(getattr(d, name), f"{where}: dmp.{name}", positive=True)
        _check_hmm(e.hmm, channels, f"{where}: hmm")
        if len(e.spread) != len(e.members):
            raise LibraryError(f"{where}: {len(e.spread)} spreads for {len(e.members)} members")
        _finite(e.spread, f"{where}: spread")  # an HMM distance can dip below 0 by noise
        if np.isnan(e.threshold) or e.threshold < 0:
            raise LibraryError(f"{where}: threshold must be >= 0, got {e.threshold!r}")


def _check_hmm(h: HMM, channels: int, where: str) -> None:
    """An exemplar HMM's arrays: S states, startprob (S,) and each row of transmat (S, S)
    probabilities summing to 1, means and variances (S, C), variances > 0."""
    for name in ("startprob", "transmat", "means"):
        _finite(getattr(h, name), f"{where}.{name}")
    _finite(h.variances, f"{where}.variances", positive=True)
    states = np.size(h.startprob)
    shapes = {"startprob": (states,), "transmat": (states, states),
              "means": (states, channels), "variances": (states, channels)}  # fmt: skip
    for name, shape in shapes.items():
        if np.shape(getattr(h, name)) != shape:
            raise LibraryError(
                f"{where}.{name} has shape {np.shape(getattr(h, name))}, {states} state(s) "
                f"and {channels} channel(s) need {shape}"
            )
    for name in ("startprob", "transmat"):
        values = np.asarray(getattr(h, name), dtype=float)
        if np.any(values < 0) or np.any(values > 1):
            raise LibraryError(f"{where}.{name}: probabilities must lie in [0, 1]")
        if not np.allclose(values.sum(axis=-1), 1.0, atol=1e-6):
            raise LibraryError(f"{where}.{name}: probabilities must sum to 1 (each row)")


def to_json_dict(library: MotionLibrary) -> dict:
    """The library file's content.

    Parameters
    ----------
    library : MotionLibrary
        The library.

    Returns
    -------
    dict
        Top level: ``format``, ``format_version``, ``dataset``, ``provenance`` (free-form),
        ``settings`` {model, channels, segmentation (null = pre-segmented, else
        threshold/window/min_length/pad), n_basis, feature_ridge, canonical, generation_ridge,
        hmm {n_states, n_iter, tol, min_covar, seed}, standardiser {mean, scale} (per channel),
        novelty_factor, fps, model_settings {model id: {setting: value}}, fusion {model id:
        quantiles}, transforms {model id: the model's fitted transform as plain arrays, e.g.
        rocket: kernels, feature_mean, feature_scale, pca_mean, components}}, ``entries``
        [{cluster, exemplar, members, label, representations {model id: array}, spread,
        threshold, dmp {weights (C x n_basis), y0, goal, tau, duration, dt, ridge}, hmm
        {startprob, transmat, means, variances, ...}}]. Units: the data's (DMP), standardised
        channels (HMM), seconds.
    """
    s = library.settings
    return {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "dataset": library.dataset,
        "provenance": library.provenance,
        "settings": {
            "model": s.model,
            "channels": list(s.channels),
            "segmentation": None if s.segmentation is None else dict(s.segmentation.__dict__),
            "n_basis": s.dmp.n_basis,
            "feature_ridge": s.dmp.ridge,
            "canonical": s.dmp.canonical,
            "generation_ridge": s.generation_ridge,
            "hmm": s.hmm.fit_options(),
            "standardiser": {
                "mean": s.standardiser.mean.tolist(),
                "scale": s.standardiser.scale.tolist(),
            },
            "novelty_factor": s.novelty_factor,
            "fps": s.fps,
            "model_settings": {k: v.params() for k, v in s.model_settings.items()},
            "fusion": {k: np.asarray(v).tolist() for k, v in s.fusion.items()},
            "transforms": (transforms := {k: v.to_dict() for k, v in s.transforms.items()}),
            # a digest per stored transform: an array changed after the file was written (a
            # swapped kernel channel, an edited bias) still has a valid shape, and would
            # otherwise give other answers silently
            "transform_digests": {k: transform_digest(v) for k, v in transforms.items()},
        },
        "entries": [_entry_dict(e) for e in library.entries],
    }


def _entry_dict(entry: LibraryEntry) -> dict:
    return {
        "cluster": entry.cluster,
        "exemplar": entry.exemplar,
        "members": list(entry.members),
        "label": entry.label,
        "representations": {k: v.tolist() for k, v in entry.representations.items()},
        "spread": entry.spread.tolist(),
        "threshold": entry.threshold if np.isfinite(entry.threshold) else None,
        "dmp": entry.dmp.to_dict(),
        "hmm": entry.hmm.to_dict(),
    }


def _representations(entry: dict, model: str) -> dict[str, np.ndarray]:
    """An entry's representations; a format-1 file held only the DMP weights ("features")."""
    if "representations" in entry:
        return {k: np.asarray(v, dtype=float) for k, v in entry["representations"].items()}
    return {"dmp": np.asarray(entry["features"], dtype=float)} if model == "dmp" else {}


def transform_digest(data: dict) -> str:
    """The BLAKE2b digest of a stored transform's plain arrays (canonical JSON)."""
    text = json.dumps(data, sort_keys=True, separators=(",", ":"), allow_nan=True)
    return hashlib.blake2b(text.encode(), digest_size=16).hexdigest()


def _load_transform(model_id: str, data: dict, digests: dict | None):
    transform = MODEL_BY_ID[model_id].library_transform if model_id in MODEL_BY_ID else None
    if transform is None:
        raise LibraryError(f"settings.transforms.{model_id}: model {model_id!r} keeps none")
    # files written before digests were kept (no transform_digests) are checked field by field
    if digests is not None and not isinstance(digests, dict):
        raise LibraryError("settings.transform_digests: must be a table of digests by model")
    if digests is not None and digests.get(model_id) != transform_digest(data):
        raise LibraryError(
            f"settings.transforms.{model_id}: does not match its digest in "
            "settings.transform_digests (the transform was changed after the file was written)"
        )
    try:
        return transform.load(data)
    except (KeyError, TypeError, ValueError) as error:
        raise LibraryError(f"settings.transforms.{model_id}: {error}") from None


def _dmp_settings(s: dict) -> DMPSettings:
    """The feature DMPs' settings from the file's ``n_basis``, ``feature_ridge`` and
    ``canonical`` (files written before the first-order phase existed: the paper's
    second-order one); LibraryError naming the file's key."""
    given = {
        "n_basis": ("n_basis", s["n_basis"]),
        "ridge": ("feature_ridge", s["feature_ridge"]),
        "canonical": ("canonical", s.get("canonical", "second-order")),
    }
    for name, (key, value) in given.items():
        _checked_settings(
            lambda v, name=name: DMPSettings.checked(name, v), value, f"settings.{key}"
        )
    return DMPSettings(**{name: value for name, (_, value) in given.items()})


def _checked_settings(make, value, where: str):
    """``make(value)``; LibraryError at ``where`` when the settings refuse it."""
    try:
        return make(value)
    except (TypeError, ValueError) as error:
        raise LibraryError(f"{where}: {error}") from None


def from_json_dict(data: dict) -> MotionLibrary:
    """The inverse of :func:`to_json_dict`.

    Parameters
    ----------
    data : dict
        A library file's content (format version 1 or 2).

    Returns
    -------
    MotionLibrary
        The library, not yet checked (:func:`load_library` checks it).

    Raises
    ------
    LibraryError
        A setting the settings classes refuse, naming it; KeyError, TypeError or ValueError for
        a damaged structure.
    """
    s = data["settings"]
    channels = tuple(s["channels"])
    settings = LibrarySettings(
        model=s["model"],
        channels=channels,
        segmentation=None
        if s["segmentation"] is None
        else SegmentationSettings(**s["segmentation"]),
        dmp=_dmp_settings(s),
        generation_ridge=float(s["generation_ridge"]),
        hmm=_checked_settings(HMMSettings.from_fit_options, s["hmm"], "settings.hmm"),
        standardiser=Standardiser(
            np.asarray(s["standardiser"]["mean"], dtype=float),
            np.asarray(s["standardiser"]["scale"], dtype=float),
        ),
        novelty_factor=float(s["novelty_factor"]),
        fps=None if s["fps"] is None else float(s["fps"]),
        model_settings={
            k: MODEL_BY_ID[k].fit_settings(**v) for k, v in s.get("model_settings", {}).items()
        },
        fusion={k: np.asarray(v, dtype=float) for k, v in s.get("fusion", {}).items()},
        transforms={
            k: _load_transform(k, v, s.get("transform_digests"))
            for k, v in s.get("transforms", {}).items()
        },
    )
    entries = []
    for e in data["entries"]:
        entries.append(
            LibraryEntry(
                cluster=int(e["cluster"]),
                exemplar=str(e["exemplar"]),
                members=tuple(e["members"]),
                representations=_representations(e, settings.model),
                dmp=DMP.from_dict(e["dmp"], channels),
                hmm=HMM.from_dict(e["hmm"]),
                spread=np.asarray(e["spread"], dtype=float),
                threshold=np.inf if e["threshold"] is None else float(e["threshold"]),
                label=e["label"],
            )
        )
    return MotionLibrary(str(data["dataset"]), settings, tuple(entries), dict(data["provenance"]))

"""The exemplar library: one entry per motion group, enough to regenerate the group's motion
and to recognise new recordings, in a portable file.

An entry holds the cluster's exemplar (its segment id, its DMP for generation, its clustering
feature vector, its Gaussian HMM), the member ids and the cluster's spread: the distance of
each member to the exemplar. The library also keeps every setting needed to treat new data
the same way (segmentation, DMP basis and ridge, the HMM settings and the per-channel
standardisation of the HMMs).

**Distance** (the library's ``model`` decides which): each model of the registry
(:mod:`motion.models`) says how its library measures the distance of a new segment to an
exemplar (its ``recognition``): ``dmp`` the paper's Euclidean distance between clustering DMP
weight vectors (the channel's units); ``hmm`` the symmetrised eq. (4) in nats per frame (see
:mod:`motion.models.hmm`); ``trajectory`` and ``dtw`` the Euclidean and the DTW distance between
standardised trajectories; ``fused`` the mean of those, each normalised by its distribution over
the training segments. What a model needs of an exemplar is stored in the entry's
``representations`` under the model's id.

**Novelty**: a segment is ``novel`` when its distance to the nearest exemplar exceeds that
cluster's ``threshold = NOVELTY_FACTOR x reach``, ``reach`` the largest distance of a member to
its exemplar (for a cluster of one segment: the median reach of the other clusters). Recognition
computes distances exactly as the spread was computed, so the threshold is in the same units.

**File format** (``FORMAT``, version ``FORMAT_VERSION``): one UTF-8 JSON object, arrays as
nested lists of numbers (floats round-trip exactly), no pickles; documented field by field in
:func:`to_json_dict`. A file of another format version is refused with a clear message.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from threadpoolctl import threadpool_limits

from motion.capture import MAX_ABS_VALUE, Dataset, Recording, excerpt, names
from motion.dmp import DMP
from motion.generation import exemplar_dmps, generate
from motion.hmm import HMM, log_likelihoods
from motion.hmm import sample as sample_hmm
from motion.models import MODEL_BY_ID, MotionModel
from motion.models.hmm import exemplar_sample
from motion.segmentation import Segment, segment_recording, settings_for
from motion.settings import (
    GENERATION_RIDGE,
    NOVELTY_FACTOR,
    APSettings,
    DMPSettings,
    HMMSettings,
    SegmentationSettings,
    Settings,
)
from motion.trajectory import Standardiser

FORMAT = "motion-library"
FORMAT_VERSION = 2  # 2: entries' "representations" by model, "model_settings", "fusion"
HMM_DEFAULTS = HMMSettings().fit_options()  # fit_hmm's keyword arguments
OWN_FIELDS = ("dmp", "hmm")  # the models whose settings are LibrarySettings fields


class LibraryError(ValueError):
    """A library file or a recording given to a library is unusable; the message says why."""


@dataclass(frozen=True)
class LibraryEntry:
    """One motion group. ``representations`` what the library's model (and, for a fused
    library, its components) needs of the exemplar, by model id (e.g. ``dmp``: the clustering
    DMP weights (C * n_basis,)); ``dmp`` its DMP fitted for generation; ``hmm`` its HMM
    (standardised channels);
    ``members`` the segment ids of the group (the exemplar among them); ``spread`` (members,)
    each member's distance to the exemplar; ``threshold`` the novelty threshold; ``label`` the
    most common ground-truth label of the members when the data set has labels, else None."""

    cluster: int
    exemplar: str
    members: tuple[str, ...]
    representations: dict[str, np.ndarray]
    dmp: DMP
    hmm: HMM
    spread: np.ndarray
    threshold: float
    label: str | None = None


@dataclass(frozen=True)
class LibrarySettings:
    """How new data is treated: ``segmentation`` None for pre-segmented data (a recording is
    one motion); DMP features with ``n_basis`` and ``feature_ridge``; generation DMPs with
    ``generation_ridge``; HMMs with ``hmm`` settings on values standardised by
    ``standardiser``; ``fps`` the frame rate of the training recordings (None: they had
    times), used for new recordings without a ``t`` column. The feature DMPs use the phase
    system ``canonical`` of the clustering's DMPs (generation DMPs the paper's).
    ``model_settings`` the fit settings of the other models the library's distance uses, by
    model id (e.g. ``trajectory``: :class:`motion.settings.TrajectorySettings`); ``fusion``
    for a fused library each component's quantiles of its training distances; ``transforms``
    what the models with a :class:`motion.models.LibraryTransform` (e.g. ``rocket``: its
    kernels, scaler and PCA) fitted on the training segments, by model id."""

    model: str
    channels: tuple[str, ...]
    segmentation: SegmentationSettings | None
    n_basis: int = DMPSettings.n_basis
    feature_ridge: float = DMPSettings.ridge
    canonical: str = DMPSettings.canonical  # the feature DMPs' phase system
    generation_ridge: float = GENERATION_RIDGE
    hmm: dict = field(default_factory=lambda: dict(HMM_DEFAULTS))
    standardiser: Standardiser | None = None
    novelty_factor: float = NOVELTY_FACTOR
    fps: float | None = None  # the training data's frame rate, for recordings without times
    model_settings: dict[str, Settings] = field(default_factory=dict)
    fusion: dict[str, np.ndarray] = field(default_factory=dict)
    transforms: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self):
        if self.model not in MODEL_BY_ID:  # the registry's dict: a registered model counts
            raise LibraryError(f"model must be one of {list(MODEL_BY_ID)}, got {self.model!r}")
        # every model the distance needs has its settings (the defaults where none are given);
        # the DMP's and the HMM's are fields of their own (every entry holds both)
        given = dict(self.model_settings)
        for model in distance_models(self.model):
            if model.id not in given and model.id not in OWN_FIELDS:
                given[model.id] = model.fit_settings()
        object.__setattr__(self, "model_settings", given)


@dataclass(frozen=True)
class MotionLibrary:
    """A data set's motion groups (``entries``, one per cluster) and the ``settings`` to use
    on new data. ``provenance``: where it came from (data set, Dagster run, ...)."""

    dataset: str
    settings: LibrarySettings
    entries: tuple[LibraryEntry, ...]
    provenance: dict = field(default_factory=dict)

    @property
    def model(self) -> str:
        return self.settings.model

    @property
    def channels(self) -> tuple[str, ...]:
        return self.settings.channels

    @cached_property
    def exemplar_samples(self) -> list[np.ndarray]:
        """Per entry, the exemplar HMM's sample for the symmetrised HMM distance."""
        return [exemplar_sample(e.hmm, e.cluster) for e in self.entries]

    def entry(self, cluster: int) -> LibraryEntry:
        for entry in self.entries:
            if entry.cluster == cluster:
                return entry
        raise LibraryError(
            f"no cluster {cluster} in the library (clusters 0..{len(self.entries) - 1})"
        )

    def generate(self, cluster: int, start=None, goal=None, duration=None, dt=None):
        """Cluster ``cluster``'s exemplar regenerated from ``start`` to ``goal`` (C,) in
        ``duration`` seconds: times (T,) and positions (T, C) (see
        :func:`motion.generation.generate`; defaults are the exemplar's own)."""
        return generate(self.entry(cluster).dmp, start, goal, duration, dt)

    def sample(self, cluster: int, n_frames: int | None = None, seed: int = 0) -> np.ndarray:
        """A motion (n_frames, C) drawn from cluster ``cluster``'s exemplar HMM, in the data's
        units (default length: the exemplar's). An HMM sample is a sequence of state visits
        with independent Gaussian frames, not a smooth path: use :meth:`generate` to drive a
        robot, this to see what the HMM learnt."""
        entry = self.entry(cluster)
        length = entry.hmm.n_frames if n_frames is None else int(n_frames)
        if length < 1:
            raise LibraryError(f"n_frames must be >= 1, got {length}")
        standardised = sample_hmm(entry.hmm, length, 1, np.random.default_rng(seed))[0]
        standardiser = self.settings.standardiser
        return standardised * standardiser.scale + standardiser.mean


# ---------------------------------------------------------------------------------------------
# Building


def distance_models(model_id: str) -> list[MotionModel]:
    """The model ``model_id`` and every model its distance uses (a fused model's components),
    each once."""
    model = MODEL_BY_ID[model_id]
    found = [MODEL_BY_ID[used] for used in model.uses]
    return [*dict.fromkeys([*found, model])]


def build_library(
    dataset: str,
    segments: Sequence[Segment],
    labels: np.ndarray,
    exemplars: np.ndarray,
    settings: LibrarySettings,
    *,
    hmms: Sequence[HMM] | None = None,
    representations: dict[str, Sequence[np.ndarray]] | None = None,
    generation_dmps: Sequence[DMP] | None = None,
    provenance: dict | None = None,
) -> MotionLibrary:
    """The library of a clustering: ``labels`` (n,) cluster per segment, ``exemplars`` (K,)
    the exemplar's segment index per cluster.

    ``hmms`` (n,), the segments' HMMs, and ``representations`` {model id: (n, ...)}, what the
    model's recognition would compute for each segment (e.g. ``dmp``: the clustering weights),
    are used when given (the pipeline has them) and computed with ``settings`` where needed
    otherwise; so are ``generation_dmps`` (K,), the exemplars' generation DMPs in cluster order
    (:func:`motion.generation.exemplar_dmps`, fitted with ``settings.generation_ridge``).
    ``settings.standardiser`` None: fitted over ``segments``. The spread of each cluster is
    measured with the library's own distance (recognition's), so the novelty thresholds are in
    its units.
    """
    labels, exemplars = np.asarray(labels), np.asarray(exemplars, dtype=int)
    if len(labels) != len(segments):
        raise LibraryError(f"{len(labels)} labels for {len(segments)} segments")
    if generation_dmps is None:
        generation_dmps = exemplar_dmps(
            segments, exemplars, settings.n_basis, settings.channels, settings.generation_ridge
        )
    if len(generation_dmps) != len(exemplars):
        raise LibraryError(f"{len(generation_dmps)} generation DMPs for {len(exemplars)} exemplars")
    if settings.standardiser is None:
        settings = replace(settings, standardiser=Standardiser.fit([s.values for s in segments]))
    # what is already known of each segment, by model id (its own HMM); filled in as needed
    known = [{} for _ in segments]
    if hmms is not None:
        for entry, hmm in zip(known, hmms, strict=True):
            entry["hmm"] = hmm
    for model_id, values in (representations or {}).items():
        for entry, value in zip(known, values, strict=True):
            entry[model_id] = np.asarray(value, dtype=float)
    models = distance_models(settings.model)
    members_of = [np.flatnonzero(labels == cluster) for cluster in range(len(exemplars))]
    true = [s.label for s in segments]
    entries = []
    for cluster, exemplar in enumerate(exemplars):
        segment = segments[int(exemplar)]
        hmm = known[int(exemplar)].get("hmm") or own_hmm(settings, segment.values)
        known[int(exemplar)]["hmm"] = hmm
        stored = {}
        for model in models:
            value = known[int(exemplar)].get(model.id)
            if value is None or isinstance(value, HMM):
                value = model.recognition.represent(settings, segment)
            if value is not None:
                stored[model.id] = np.asarray(value, dtype=float)
        member_labels = [true[m] for m in members_of[cluster] if true[m] is not None]
        entries.append(
            LibraryEntry(
                cluster=cluster,
                exemplar=segment.segment_id,
                members=tuple(segments[m].segment_id for m in members_of[cluster]),
                representations=stored,
                dmp=generation_dmps[cluster],
                hmm=hmm,
                spread=np.zeros(len(members_of[cluster])),
                threshold=np.inf,
                label=pd.Series(member_labels).mode().iloc[0] if member_labels else None,
            )
        )
    library = MotionLibrary(dataset, settings, tuple(entries), dict(provenance or {}))
    model = MODEL_BY_ID[settings.model]
    if model.recognition.prepare is not None:
        library = replace(library, settings=model.recognition.prepare(library, segments, known))
    spreads = [
        np.array(
            [
                model.recognition.distances(library, segments[m], known[m])[cluster]
                for m in members_of[cluster]
            ]
        )
        for cluster in range(len(exemplars))
    ]
    thresholds = novelty_thresholds(spreads, settings.novelty_factor)
    entries = tuple(
        replace(entry, spread=spread, threshold=threshold)
        for entry, spread, threshold in zip(library.entries, spreads, thresholds, strict=True)
    )
    return replace(library, entries=entries)


def novelty_thresholds(spreads: Sequence[np.ndarray], factor: float) -> list[float]:
    """Per cluster ``factor x reach``: reach the largest member distance to the exemplar; for
    a cluster without other members the median reach of those that have some. When no cluster
    has two members there is no spread to learn from: infinity (nothing is novel)."""
    reaches = [float(np.max(s)) if len(s) > 1 else None for s in spreads]
    known = [r for r in reaches if r is not None and r > 0]
    fallback = float(np.median(known)) if known else np.inf
    return [factor * (r if r is not None and r > 0 else fallback) for r in reaches]


def own_hmm(settings: LibrarySettings, values: np.ndarray) -> HMM:
    """The HMM of a segment (T, C) fitted as the library's settings say."""
    from motion.hmm import fit_hmm

    return fit_hmm(settings.standardiser(values), **settings.hmm)


# ---------------------------------------------------------------------------------------------
# Recognition

RECOGNITION_COLUMNS = (
    "recording_id",
    "segment",
    "start_frame",
    "stop_frame",
    "cluster",
    "exemplar",
    "label",
    "distance",
    "threshold",
    "novel",
    "hmm_cluster",
)


def recognize(
    library: MotionLibrary,
    recordings: Sequence[Recording],
    progress: Callable[[int, int], None] | None = None,
) -> pd.DataFrame:
    """One row per segment of ``recordings``, segmented and modelled as the library says;
    channels named as the library's in another order are reordered. ``progress(done, total)``
    is called after each segment of a recording (for a progress bar on long inputs).

    Columns: ``RECOGNITION_COLUMNS`` (``cluster``/``exemplar`` the nearest exemplar by the
    library's distance, ``label`` that cluster's label if known, ``novel`` distance >
    threshold, ``hmm_cluster`` the exemplar HMM under which the segment is most likely), then
    ``log_likelihood_<k>``: log P(segment | cluster k's exemplar HMM) per frame (nats). A
    recording in which the segmentation finds no motion gives no row.
    """
    rows = []
    # One segment's algebra is tiny (a 10 x 10 solve, K small forward passes): BLAS threads
    # only wait for each other, and on a busy 2-core machine that made one LASA recording
    # take 25-30 ms instead of 8 (measured).
    with threadpool_limits(limits=1, user_api="blas"):
        for recording in recordings:
            recording = in_library_order(library, recording)
            check_recording(library, recording)
            presegmented = library.settings.segmentation is None
            settings = library.settings.segmentation or SegmentationSettings()
            segments = segment_recording(recording, settings, presegmented)
            for done, segment in enumerate(segments, start=1):
                rows.append(recognize_segment(library, segment))
                if progress is not None:
                    progress(done, len(segments))
    columns = list(RECOGNITION_COLUMNS) + [f"log_likelihood_{e.cluster}" for e in library.entries]
    return pd.DataFrame(rows, columns=columns)


def recognize_segment(library: MotionLibrary, segment: Segment) -> dict:
    """The row of :func:`recognize` for one segment."""
    settings = library.settings
    if segment.n_frames < 3:
        raise LibraryError(
            f"recording {segment.recording_id}: segment of {segment.n_frames} frame(s); "
            "a motion model needs at least 3"
        )
    exemplar_hmms = [e.hmm for e in library.entries]
    sequence = settings.standardiser(segment.values)[None]
    per_frame = log_likelihoods(exemplar_hmms, sequence)[0] / segment.n_frames
    distances = MODEL_BY_ID[settings.model].recognition.distances(library, segment, {})
    nearest = int(np.argmin(distances))
    entry = library.entries[nearest]
    row = {
        "recording_id": segment.recording_id,
        "segment": segment.segment_id,
        "start_frame": segment.start,
        "stop_frame": segment.stop,
        "cluster": entry.cluster,
        "exemplar": entry.exemplar,
        "label": entry.label,
        "distance": float(distances[nearest]),
        "threshold": entry.threshold,
        "novel": bool(distances[nearest] > entry.threshold),
        "hmm_cluster": library.entries[int(np.argmax(per_frame))].cluster,
    }
    row.update(
        {
            f"log_likelihood_{e.cluster}": float(v)
            for e, v in zip(library.entries, per_frame, strict=True)
        }
    )
    return row


def in_library_order(library: MotionLibrary, recording: Recording) -> Recording:
    """``recording`` with its channels in the library's order (the same names in another
    order are reordered); LibraryError naming the missing and extra channels otherwise."""
    have, want = tuple(recording.channels), tuple(library.channels)
    if have == want:
        return recording
    if sorted(have) != sorted(want) or len(set(have)) != len(have):
        missing = [c for c in want if c not in have]
        extra = [c for c in have if c not in want]
        raise LibraryError(
            f"recording {recording.recording_id}: channels {names(have)} are not the library's "
            f"{names(want)} (missing {names(missing)}, extra {names(extra)})"
        )
    order = [have.index(c) for c in want]
    return replace(recording, channels=want, values=recording.values[:, order])


def check_recording(library: MotionLibrary, recording: Recording) -> None:
    """Refuse a recording the library cannot treat (other channels, non-finite values, one
    frame, values above ``MAX_ABS_VALUE``, as a recording file is refused); one
    whose channels are the library's in another order must be put in order first
    (:func:`in_library_order`)."""
    if tuple(recording.channels) != tuple(library.channels):
        raise LibraryError(
            f"recording {recording.recording_id}: channels {names(recording.channels)} differ "
            f"from the library's {names(library.channels)}"
        )
    if not np.all(np.isfinite(recording.values)):
        frame = int(np.flatnonzero(~np.all(np.isfinite(recording.values), axis=1))[0])
        raise LibraryError(f"recording {recording.recording_id}: frame {frame} is not finite")
    # what read_recording_csv refuses in a file, refused the same way in a frame table
    if recording.n_frames < 2:
        raise LibraryError(
            f"recording {recording.recording_id}: only one frame; a motion needs at least two"
        )
    if np.any(np.abs(recording.values) > MAX_ABS_VALUE):
        frame = int(np.flatnonzero(np.any(np.abs(recording.values) > MAX_ABS_VALUE, axis=1))[0])
        raise LibraryError(
            f"recording {recording.recording_id}: frame {frame} holds a value above "
            f"{MAX_ABS_VALUE:g} in magnitude: the models' distances would overflow; record it "
            "in other units"
        )


def recordings_from_frames(frames: pd.DataFrame, channels: Sequence[str]) -> list[Recording]:
    """Recordings from a frame table: one row per frame, the library's ``channels`` as columns,
    ``t`` (seconds) and optionally ``recording_id`` (several recordings in one table)."""
    missing = [c for c in ("t", *channels) if c not in frames.columns]
    if missing:
        raise LibraryError(
            f"the frame table lacks column(s) {names(missing)}; it needs 't' (seconds) and the "
            f"library's channels {names(channels)} (and optionally 'recording_id')"
        )
    groups = (
        frames.groupby("recording_id", sort=False)
        if "recording_id" in frames
        else [("recording", frames)]
    )
    recordings = []
    for recording_id, table in groups:
        try:
            values = table[list(channels)].to_numpy(dtype=float)
            times = table["t"].to_numpy(dtype=float)
        except (TypeError, ValueError):
            raise LibraryError(
                f"recording {excerpt(recording_id)}: a value of 't' or of a channel is not a number"
            ) from None
        if not np.all(np.diff(times) > 0):
            raise LibraryError(f"recording {recording_id}: times 't' must increase frame by frame")
        recordings.append(Recording(str(recording_id), tuple(channels), times, values))
    return recordings


# ---------------------------------------------------------------------------------------------
# The file format


def save_library(library: MotionLibrary, path: Path) -> Path:
    """Write the library as JSON (see the module docstring); returns the path."""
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
    """Read a library file written by :func:`save_library`; :class:`LibraryError` (one line:
    the file, the entry, the field) if it is not one, of another format version, or holds a
    value that would give wrong answers (:func:`check_library`)."""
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
    """Refuse a library that would give wrong answers silently: every number finite and in
    range (features, DMP weights, start and goal, tau > 0, spreads finite, thresholds >= 0, the
    standardiser's scales > 0, n_basis >= 1), at least one entry, clusters numbered 0..K-1, each
    exemplar among its members, no segment in two clusters. LibraryError naming the entry and
    the field (the caller adds the file)."""
    s = library.settings
    channels = len(s.channels)
    if channels == 0 or len(set(s.channels)) != channels:
        raise LibraryError(f"settings.channels: {list(s.channels)} (none, or a name twice)")
    if not (isinstance(s.n_basis, int) and s.n_basis >= 1):
        raise LibraryError(f"settings.n_basis: must be an integer >= 1, got {s.n_basis!r}")
    for name in ("feature_ridge", "generation_ridge"):
        _finite(getattr(s, name), f"settings.{name}", non_negative=True)
    _finite(s.novelty_factor, "settings.novelty_factor", positive=True)
    if s.fps is not None:
        _finite(s.fps, "settings.fps", positive=True)
    if s.standardiser is not None:
        _finite(s.standardiser.mean, "settings.standardiser.mean")
        _finite(s.standardiser.scale, "settings.standardiser.scale", positive=True)
    for model in distance_models(s.model):
        if model.library_transform is not None and model.id not in s.transforms:
            raise LibraryError(f"settings.transforms.{model.id}: missing (the model needs it)")
    for model, transform in s.transforms.items():
        if hasattr(transform, "check_channels"):
            try:
                transform.check_channels(channels)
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
        if np.shape(d.weights) != (channels, s.n_basis):
            raise LibraryError(
                f"{where}: dmp.weights has shape {np.shape(d.weights)}, the settings say "
                f"({channels}, {s.n_basis})"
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
    """The file's content. Top level: ``format``, ``format_version``, ``dataset``,
    ``provenance`` (free-form), ``settings`` {model, channels, segmentation (null =
    pre-segmented, else threshold/window/min_length/pad), n_basis, feature_ridge,
    canonical, generation_ridge, hmm {n_states, n_iter, tol, min_covar, seed}, standardiser {mean,
    scale} (per channel), novelty_factor, fps, model_settings {model id: {setting: value}},
    fusion {model id: quantiles}, transforms {model id: the model's fitted transform as plain
    arrays, e.g. rocket: kernels, feature_mean, feature_scale, pca_mean, components}},
    ``entries`` [{cluster, exemplar, members, label,
    representations {model id: array}, spread, threshold, dmp {weights (C x n_basis), y0,
    goal, tau, duration, dt, ridge}, hmm {startprob, transmat, means, variances, ...}}].
    Units: the data's (DMP), standardised channels (HMM), seconds."""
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
            "n_basis": s.n_basis,
            "feature_ridge": s.feature_ridge,
            "canonical": s.canonical,
            "generation_ridge": s.generation_ridge,
            "hmm": dict(s.hmm),
            "standardiser": {
                "mean": s.standardiser.mean.tolist(),
                "scale": s.standardiser.scale.tolist(),
            },
            "novelty_factor": s.novelty_factor,
            "fps": s.fps,
            "model_settings": {k: v.params() for k, v in s.model_settings.items()},
            "fusion": {k: np.asarray(v).tolist() for k, v in s.fusion.items()},
            "transforms": {k: v.to_dict() for k, v in s.transforms.items()},
        },
        "entries": [_entry_dict(e) for e in library.entries],
    }


def _entry_dict(entry: LibraryEntry) -> dict:
    dmp, hmm = entry.dmp, entry.hmm
    return {
        "cluster": entry.cluster,
        "exemplar": entry.exemplar,
        "members": list(entry.members),
        "label": entry.label,
        "representations": {k: v.tolist() for k, v in entry.representations.items()},
        "spread": entry.spread.tolist(),
        "threshold": entry.threshold if np.isfinite(entry.threshold) else None,
        "dmp": {
            "weights": dmp.weights.tolist(),
            "y0": dmp.y0.tolist(),
            "goal": dmp.goal.tolist(),
            "tau": dmp.tau,
            "duration": dmp.duration,
            "dt": dmp.dt,
            "ridge": dmp.ridge,
        },
        "hmm": {
            "startprob": hmm.startprob.tolist(),
            "transmat": hmm.transmat.tolist(),
            "means": hmm.means.tolist(),
            "variances": hmm.variances.tolist(),
            "iterations": hmm.iterations,
            "converged": hmm.converged,
            "n_frames": hmm.n_frames,
            "log_likelihood": hmm.log_likelihood,
            "settings": hmm.settings,
            "warnings": list(hmm.warnings),
            "collapsed_states": list(hmm.collapsed_states),
        },
    }


def _representations(entry: dict, model: str) -> dict[str, np.ndarray]:
    """An entry's representations; a format-1 file held only the DMP weights ("features")."""
    if "representations" in entry:
        return {k: np.asarray(v, dtype=float) for k, v in entry["representations"].items()}
    return {"dmp": np.asarray(entry["features"], dtype=float)} if model == "dmp" else {}


def _load_transform(model_id: str, data: dict):
    transform = MODEL_BY_ID[model_id].library_transform if model_id in MODEL_BY_ID else None
    if transform is None:
        raise LibraryError(f"settings.transforms.{model_id}: model {model_id!r} keeps none")
    try:
        return transform.load(data)
    except (KeyError, TypeError, ValueError) as error:
        raise LibraryError(f"settings.transforms.{model_id}: {error}") from None


def from_json_dict(data: dict) -> MotionLibrary:
    """The inverse of :func:`to_json_dict`."""
    s = data["settings"]
    channels = tuple(s["channels"])
    settings = LibrarySettings(
        model=s["model"],
        channels=channels,
        segmentation=None
        if s["segmentation"] is None
        else SegmentationSettings(**s["segmentation"]),
        n_basis=int(s["n_basis"]),
        feature_ridge=float(s["feature_ridge"]),
        # files written before the first-order phase existed: the paper's second-order one
        canonical=str(s.get("canonical", "second-order")),
        generation_ridge=float(s["generation_ridge"]),
        hmm=dict(s["hmm"]),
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
        transforms={k: _load_transform(k, v) for k, v in s.get("transforms", {}).items()},
    )
    entries = []
    for e in data["entries"]:
        d, h = e["dmp"], e["hmm"]
        entries.append(
            LibraryEntry(
                cluster=int(e["cluster"]),
                exemplar=str(e["exemplar"]),
                members=tuple(e["members"]),
                representations=_representations(e, settings.model),
                dmp=DMP(
                    weights=np.asarray(d["weights"], dtype=float),
                    y0=np.asarray(d["y0"], dtype=float),
                    goal=np.asarray(d["goal"], dtype=float),
                    tau=float(d["tau"]),
                    duration=float(d["duration"]),
                    dt=float(d["dt"]),
                    channels=channels,
                    ridge=float(d["ridge"]),
                ),
                hmm=HMM(
                    startprob=np.asarray(h["startprob"], dtype=float),
                    transmat=np.asarray(h["transmat"], dtype=float),
                    means=np.asarray(h["means"], dtype=float),
                    variances=np.asarray(h["variances"], dtype=float),
                    iterations=int(h["iterations"]),
                    converged=bool(h["converged"]),
                    n_frames=int(h["n_frames"]),
                    log_likelihood=float(h["log_likelihood"]),
                    settings=dict(h["settings"]),
                    warnings=tuple(h["warnings"]),
                    collapsed_states=tuple(h["collapsed_states"]),
                ),
                spread=np.asarray(e["spread"], dtype=float),
                threshold=np.inf if e["threshold"] is None else float(e["threshold"]),
                label=e["label"],
            )
        )
    return MotionLibrary(str(data["dataset"]), settings, tuple(entries), dict(data["provenance"]))


# ---------------------------------------------------------------------------------------------
# A library straight from a data set (without the pipeline)


def segmentation_for(dataset: Dataset) -> SegmentationSettings | None:
    """The data set's segmentation settings (its ``dataset.toml`` defaults), None if it is
    pre-segmented."""
    return None if dataset.presegmented else settings_for(dataset)


def library_settings(
    model: str,
    channels: Sequence[str],
    segmentation: SegmentationSettings | None,
    defaults: dict,
    *,
    segments: Sequence[Segment],
    fps: float | None = None,
    given: dict[str, Settings] | None = None,
    **options,
) -> LibrarySettings:
    """The settings of a ``model`` library: the fit settings of every model its distance uses
    from ``given`` {model id: settings} where there, else the data set's ``defaults``; the DMP
    features' and HMMs' settings likewise (every library stores exemplar DMPs and HMMs); the
    standardiser and the models' library transforms fitted over ``segments``; ``options``
    other :class:`LibrarySettings` fields
    (``generation_ridge``, ``novelty_factor``)."""
    given = dict(given or {})
    chosen = {
        m.id: given.get(m.id) or m.fit_settings.resolve(defaults, m.id)
        for m in {*distance_models(model), MODEL_BY_ID["dmp"], MODEL_BY_ID["hmm"]}
    }
    dmp, hmm = chosen.pop("dmp"), chosen.pop("hmm")
    standardiser = Standardiser.fit([s.values for s in segments])
    transforms = {
        m.id: m.library_transform.fit(segments, chosen[m.id], standardiser)
        for m in distance_models(model)
        if m.library_transform is not None
    }
    return LibrarySettings(
        model=model,
        channels=tuple(channels),
        segmentation=segmentation,
        n_basis=dmp.n_basis,
        feature_ridge=dmp.ridge,
        canonical=dmp.canonical,
        hmm=hmm.fit_options(),
        standardiser=standardiser,
        fps=fps,
        model_settings=chosen,
        transforms=transforms,
        **options,
    )


def library_from_dataset(
    dataset: Dataset,
    model: str = "dmp",
    *,
    recording_ids: Sequence[str] | None = None,
    preference: str | float | None = None,
) -> MotionLibrary:
    """Cluster ``dataset`` (only ``recording_ids`` if given) as the pipeline's ``ap_<model>``
    does with the data set's defaults (every setting of :mod:`motion.settings` from its
    ``dataset.toml``, else the library's) and build its library.

    For experiments and robots without Dagster; the pipeline's ``motion_library_<model>``
    assets build theirs from the stored assets instead (same steps, any config).
    """
    from motion.affinity import affinity_propagation
    from motion.models import fit_and_compare
    from motion.segmentation import segment_dataset
    from motion.sweep import merged_by_silhouette, numeric_preference

    if recording_ids is not None:
        keep = set(recording_ids)
        dataset = replace(
            dataset, recordings=tuple(r for r in dataset.recordings if r.recording_id in keep)
        )
    segmentation = segmentation_for(dataset)
    segments = segment_dataset(dataset, segmentation or SegmentationSettings())
    fitted = fit_and_compare(MODEL_BY_ID[model], segments, dataset.defaults, dataset.channels)
    settings = library_settings(
        model, dataset.channels, segmentation, dataset.defaults, segments=segments, fps=dataset.fps
    )
    S = fitted[model][1].matrix
    ap = APSettings.resolve(dataset.defaults, model, preference=preference)
    value, _ = numeric_preference(S, ap.preference, **ap.options())
    result = affinity_propagation(S, **{**ap.params(), "preference": value})
    if ap.preference == "merged":
        result = merged_by_silhouette(S, result).result
    hmms = fitted["hmm"][0] if "hmm" in fitted else None
    return build_library(
        dataset.name,
        segments,
        result.labels,
        result.exemplars,
        settings,
        hmms=hmms,
        provenance={
            "built_by": "motion.library.library_from_dataset",
            "ap_converged": result.converged,
        },
    )

"""The exemplar library's types: an entry per motion group, the settings that treat new
data the same way, and the library itself (see :mod:`motion.library`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np

from motion.data.standardise import Standardiser
from motion.library.generation import generate_motion
from motion.models import MODEL_BY_ID, MotionModel
from motion.models.dmp.primitive import DMP
from motion.models.hmm.gaussian_hmm import HMM
from motion.models.hmm.gaussian_hmm import sample as sample_hmm
from motion.models.hmm.record import exemplar_sample
from motion.settings import (
    GENERATION_RIDGE,
    NOVELTY_FACTOR,
    DMPSettings,
    HMMSettings,
    SegmentationSettings,
    Settings,
)

# every entry holds an exemplar DMP and HMM, whatever the library's distance: these models'
# settings are fields of LibrarySettings (``dmp``, ``hmm``), not entries of model_settings
EXEMPLAR_MODELS = ("dmp", "hmm")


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
    one motion); DMP features (the clustering weights) with the ``dmp`` settings (n_basis,
    ridge, the phase system canonical; generation DMPs use the paper's phase) and generation
    DMPs with ``generation_ridge``; HMMs with the ``hmm`` settings on values standardised by
    ``standardiser``; ``fps`` the frame rate of the training recordings (None: they had
    times), used for new recordings without a ``t`` column.
    ``model_settings`` the fit settings of the other models the library's distance uses, by
    model id (e.g. ``trajectory``: :class:`motion.settings.TrajectorySettings`); ``fusion``
    for a fused library each component's quantiles of its training distances; ``transforms``
    what the models with a :class:`motion.models.LibraryTransform` (e.g. ``rocket``: its
    kernels, scaler and PCA) fitted on the training segments, by model id."""

    model: str
    channels: tuple[str, ...]
    segmentation: SegmentationSettings | None
    dmp: DMPSettings = field(default_factory=DMPSettings)
    generation_ridge: float = GENERATION_RIDGE
    hmm: HMMSettings = field(default_factory=HMMSettings)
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
            if model.id not in given and model.id not in EXEMPLAR_MODELS:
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
        :func:`motion.library.generation.generate_motion`; defaults are the exemplar's own)."""
        return generate_motion(self.entry(cluster).dmp, start, goal, duration, dt)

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


def distance_models(model_id: str) -> list[MotionModel]:
    """The models a library's distance uses.

    Parameters
    ----------
    model_id : str
        The library's model id.

    Returns
    -------
    list of MotionModel
        ``model_id``'s model and every model it uses (a fused model's components), each once.
    """
    model = MODEL_BY_ID[model_id]
    found = [MODEL_BY_ID[used] for used in model.uses]
    return [*dict.fromkeys([*found, model])]

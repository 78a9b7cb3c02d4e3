"""The registry of motion models: one entry per kind of model a segment becomes.

The ``id`` is the asset suffix (``dmp_models``, ``ap_dmp``, ...), the MLflow ``model`` tag and
the library's ``model``; ``features_tag`` the MLflow ``features`` tag of its clusterings;
``has_features`` whether it gives Euclidean feature vectors (Ward and K-means apply only then);
``fit`` turns segments into models with ``fit_settings``, ``similarity`` models into the
similarity matrix S (n, n) (and the feature vectors, if any) with ``similarity_settings``.
The pipeline builds the per-model assets (models, similarity, clusterings, sweep, subset check,
evaluation, library, asset checks) by looping over :data:`MOTION_MODELS`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from motion.dmp import DMP, feature_matrix, fit_dmp
from motion.hmm import HMM, Standardiser, fit_hmm, hmm_distances, scale_distances
from motion.segmentation import Segment
from motion.settings import (
    DMPSettings,
    DMPSimilaritySettings,
    HMMDistanceSettings,
    HMMSettings,
    Settings,
)
from motion.similarity import negative_euclidean

Progress = Callable[[str], None] | None


def fit_dmps(
    segments: Sequence[Segment], settings: DMPSettings, channels=(), progress: Progress = None
) -> list[DMP]:
    """A DMP (eqs. 1-3) per segment."""
    return [fit_dmp(s.times, s.values, channels=channels, **settings.params()) for s in segments]


def dmp_similarity(
    models: list[DMP], segments, settings: DMPSimilaritySettings, progress: Progress = None
) -> tuple[np.ndarray, np.ndarray]:
    """S: minus the (squared) Euclidean distance between the weight vectors; the vectors."""
    features = feature_matrix(models)
    return negative_euclidean(features, squared=settings.squared), features


def fit_hmms(
    segments: Sequence[Segment], settings: HMMSettings, channels=(), progress: Progress = None
) -> list[HMM]:
    """A diagonal Gaussian HMM per segment, on values standardised per channel over all the
    segments; a fit that cannot be made names its segment."""
    standardise = Standardiser.fit([s.values for s in segments])
    models = []
    for number, segment in enumerate(segments):
        try:
            models.append(fit_hmm(standardise(segment.values), **settings.fit_options()))
        except ValueError as error:
            raise ValueError(f"segment {segment.segment_id}: {error}") from error
        if progress is not None and ((number + 1) % 50 == 0 or number + 1 == len(segments)):
            progress(f"fitted {number + 1} of {len(segments)} HMMs")
    return models


def hmm_similarity(
    models: list[HMM], segments, settings: HMMDistanceSettings, progress: Progress = None
) -> tuple[np.ndarray, None]:
    """S: minus the symmetrised Monte-Carlo distance of eq. (4) after ``settings.scaling``
    (:func:`motion.hmm.scale_distances`); no feature vectors."""
    distances = hmm_unscaled_distances(models, segments, settings, progress)
    return -scale_distances(distances, settings.scaling), None


def hmm_unscaled_distances(
    models: list[HMM], segments, settings: HMMDistanceSettings, progress: Progress = None
) -> np.ndarray:
    """The symmetrised Monte-Carlo distances of eq. (4) (n, n) between ``models`` of
    ``segments`` (their lengths set the samples'), before any scaling."""
    return hmm_distances(
        models,
        [s.n_frames for s in segments],
        settings.n_samples,
        settings.distance_seed,
        sample_length=settings.sample_length,
        progress=progress,
    )


@dataclass(frozen=True)
class MotionModel:
    id: str
    features_tag: str
    has_features: bool
    description: str
    fit_settings: type[Settings]
    fit: Callable[..., list]
    similarity_settings: type[Settings]
    similarity: Callable[..., tuple[np.ndarray, np.ndarray | None]]


MOTION_MODELS = (
    MotionModel(
        "dmp",
        "paper",
        True,
        "Dynamic Movement Primitive per segment (motion.dmp); similarity: minus the Euclidean "
        "distance between the weight vectors",
        DMPSettings,
        fit_dmps,
        DMPSimilaritySettings,
        dmp_similarity,
    ),
    MotionModel(
        "hmm",
        "hmm",
        False,
        "diagonal Gaussian HMM per segment (motion.hmm); similarity: minus the symmetrised "
        "Monte-Carlo distance of eq. (4)",
        HMMSettings,
        fit_hmms,
        HMMDistanceSettings,
        hmm_similarity,
    ),
)
MODEL_IDS = tuple(m.id for m in MOTION_MODELS)
MODEL_BY_ID = {m.id: m for m in MOTION_MODELS}

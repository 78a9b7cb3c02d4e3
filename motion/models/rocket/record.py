"""Model ``rocket``: random-convolution (MiniRocket) features of the standardised trajectories,
standardised and reduced by PCA (:mod:`motion.models.rocket.minirocket`); similarity minus the
Euclidean distance between those vectors, which are also the features of Ward and K-means.

The trajectory model compares frame k with frame k; the kernels instead measure, at many time
scales (dilations) and on random channel combinations, how often a local pattern (a rise, a
dip, a bend) lies above a level learnt from the data, wherever in the motion it happens: a
gesture recorded a little early or late gives nearly the same features. The library keeps the
fitted transform (kernels, scaler, PCA) as arrays, so a new recording becomes the same features.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from motion.data.segmentation import Segment
from motion.data.standardise import Standardiser
from motion.models._base import (
    LibraryTransform,
    MotionModel,
    Progress,
    Similarities,
    euclidean_recognition,
)
from motion.models.rocket.minirocket import RocketTransform, fit_rocket, series_panel
from motion.settings import NoSettings, RocketSettings
from motion.similarity.candidate_pairs import CandidatePairs, euclidean_candidate_pairs
from motion.similarity.matrices import negative_euclidean
from motion.similarity.pair_distances import EuclideanPairs, RunnerPairs
from motion.similarity.parallel import BlockRunner


@dataclass(frozen=True)
class RocketFeatures:
    """A data set's rocket vectors: ``features`` (n_segments, d), made by ``transform`` from the
    standardised trajectories (``standardiser``), fitted with ``settings``."""

    features: np.ndarray
    transform: RocketTransform
    standardiser: Standardiser
    settings: RocketSettings

    def __len__(self) -> int:
        return len(self.features)


def fit_transform(segments: Sequence[Segment], settings: RocketSettings, standardiser=None):
    """The transform fitted on ``segments`` with ``settings`` (the standardiser fitted over
    them unless given), and the segments' features (n, d)."""
    standardiser = standardiser or Standardiser.fit([s.values for s in segments])
    panel = series_panel([s.values for s in segments], standardiser, settings.n_frames)
    transform, features = fit_rocket(
        panel, settings.n_kernels, settings.n_components, settings.rocket_seed
    )
    return transform, features, standardiser


def fit_rocket_features(
    segments: Sequence[Segment],
    settings: RocketSettings,
    channels=(),
    progress: Progress = None,
    upstream=None,
) -> RocketFeatures:
    """Each segment's rocket vector (see the module docstring)."""
    transform, features, standardiser = fit_transform(segments, settings)
    return RocketFeatures(features, transform, standardiser, settings)


def rocket_similarity(
    models: RocketFeatures,
    segments,
    settings: NoSettings,
    progress: Progress = None,
    runner: BlockRunner | None = None,
) -> Similarities:
    """S: minus the Euclidean distance between the rocket vectors; the vectors. ``runner``
    (e.g. Dask workers, :mod:`motion.similarity.parallel`): the distances in blocks of rows as its
    tasks, the same values bit for bit (each pair is the same cdist call)."""
    if runner is None:
        return Similarities(negative_euclidean(models.features), models.features)
    everything = np.arange(len(models.features))
    distances = RunnerPairs(EuclideanPairs(models.features), runner).distances(
        everything, everything
    )
    np.fill_diagonal(distances, 0.0)
    np.negative(distances, out=distances)
    return Similarities(distances, models.features)


def rocket_candidate_pairs(
    models: RocketFeatures,
    segments,
    settings: NoSettings,
    progress: Progress = None,
    runner: BlockRunner | None = None,
) -> CandidatePairs:
    """The same similarity as :func:`rocket_similarity`, computed only for the pairs asked for
    (:mod:`motion.similarity.candidate_pairs`); the vectors are their own proxy. ``runner``: unused
    here (nothing is computed before it is asked for; :meth:`CandidatePairs.computed_by` sends
    leveraged AP's columns and the neighbour searches to it)."""
    return euclidean_candidate_pairs(models.features)


def library_transform(segments: Sequence[Segment], settings: RocketSettings, standardiser):
    """What a library stores to treat new recordings as the training segments were: the
    transform fitted on them (the same, fit for fit, as the pipeline's)."""
    return fit_transform(segments, settings, standardiser)[0]


def check_transform(transform: RocketTransform, settings) -> None:
    """ValueError when the stored transform does not fit the library's channels and
    ``model_settings.rocket.n_frames`` (see RocketTransform.check_channels, check_frames)."""
    transform.check_channels(len(settings.channels))
    if "rocket" not in settings.model_settings:
        raise ValueError("model_settings.rocket: missing (the transform needs its n_frames)")
    transform.check_frames(settings.model_settings["rocket"].n_frames)


def represent(settings, segment: Segment) -> np.ndarray:
    """A segment's rocket vector (d,) with the library's stored transform."""
    n_frames = settings.model_settings["rocket"].n_frames
    panel = series_panel([segment.values], settings.standardiser, n_frames)
    return settings.transforms["rocket"](panel)[0]


MODEL = MotionModel(
    id="rocket",
    description="MiniRocket features of the standardised trajectories "
    "(motion.models.rocket.minirocket), "
    "standardised, reduced by PCA; similarity: minus the Euclidean distance",
    fit_settings=RocketSettings,
    fit=fit_rocket_features,
    similarity_settings=NoSettings,
    similarity=rocket_similarity,
    has_features=True,
    features_tag="rocket",
    recognition=euclidean_recognition(
        "rocket", represent, lambda settings: (settings.transforms["rocket"].n_features,)
    ),
    describe_fit=lambda models, segments: {
        "features_per_model": int(models.features.shape[1]),
        "kernel_features": models.transform.n_raw,
    },
    distributes=True,
    candidate_pairs=rocket_candidate_pairs,
    # the library reuses rocket_models' transform (the MiniRocket + PCA fit: 80 s at 100,000)
    library_uses=("rocket",),
    library_transform=LibraryTransform(
        library_transform,
        RocketTransform.from_dict,
        of_models=lambda models: models.transform,
        check=check_transform,
    ),
)

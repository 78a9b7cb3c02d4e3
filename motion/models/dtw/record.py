"""Model ``dtw``: multichannel (dependent) DTW with a Sakoe-Chiba band
(:mod:`motion.models.dtw.distance`) between the standardised trajectories of
:mod:`motion.data.standardise` (each segment resampled to
``n_frames`` frames, each channel standardised over the data set); similarity minus the DTW
distance. A precomputed distance only: AP, HAC (but Ward), K-medoids and spectral apply."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from motion.data.segmentation import Segment
from motion.data.standardise import Standardiser, standardised_trajectory
from motion.models._base import MotionModel, Progress, Recognition, Similarities
from motion.models.dtw.distance import (
    DTWPairDistances,
    band_radius,
    dtw_distance_matrix,
    dtw_distances_to,
)
from motion.settings import DTWSettings, NoSettings
from motion.similarity.candidate_pairs import CandidatePairs
from motion.similarity.parallel import BlockRunner


def fit_series(
    segments: Sequence[Segment],
    settings: DTWSettings,
    channels=(),
    progress: Progress = None,
    upstream=None,
) -> DTWSeries:
    """Per segment its standardised trajectory (n_frames, C), and the band it is compared in
    (the radius travels with the series: see :func:`dtw_similarity`)."""
    standardiser = Standardiser.fit([s.values for s in segments])
    series = [standardised_trajectory(s.values, standardiser, settings.n_frames) for s in segments]
    return DTWSeries(tuple(series), band_radius(settings.n_frames, settings.band), settings)


@dataclass(frozen=True)
class DTWSeries:
    """The standardised series of a data set's segments, each (n_frames, C), and ``radius``,
    the Sakoe-Chiba band in frames they are compared in (from ``settings``)."""

    series: tuple[np.ndarray, ...]
    radius: int
    settings: DTWSettings

    def __len__(self) -> int:
        return len(self.series)


def dtw_similarity(
    models: DTWSeries,
    segments,
    settings: NoSettings,
    progress: Progress = None,
    runner: BlockRunner | None = None,
) -> Similarities:
    """S: minus the DTW distance between every two series, within their band; computed in
    blocks by ``runner`` where given (:mod:`motion.similarity.parallel`)."""
    return Similarities(-dtw_distance_matrix(models.series, models.radius, runner))


def dtw_candidate_pairs(
    models: DTWSeries,
    segments,
    settings: NoSettings,
    progress: Progress = None,
    runner: BlockRunner | None = None,
) -> CandidatePairs:
    """The same similarity as :func:`dtw_similarity`, computed only for the pairs asked for
    (:mod:`motion.similarity.candidate_pairs`); the proxy: the series themselves, flattened (the
    Euclidean distance, DTW without warping). ``runner``: unused (nothing here computes
    distances before they are asked for; :meth:`CandidatePairs.computed_by` sends those)."""
    proxy = np.stack([s.ravel() for s in models.series])
    return CandidatePairs(DTWPairDistances(models.series, models.radius), proxy)


def represent(settings, segment: Segment) -> np.ndarray:
    n_frames = settings.model_settings["dtw"].n_frames
    return standardised_trajectory(segment.values, settings.standardiser, n_frames)


def distances(library, segment: Segment, known: dict) -> np.ndarray:
    dtw = library.settings.model_settings["dtw"]
    if "dtw" not in known:
        known["dtw"] = represent(library.settings, segment)
    exemplars = [e.representations["dtw"] for e in library.entries]
    return dtw_distances_to(known["dtw"], exemplars, band_radius(dtw.n_frames, dtw.band))


MODEL = MotionModel(
    id="dtw",
    description="multichannel DTW (Sakoe-Chiba band) between the standardised trajectories "
    "(motion.models.dtw.distance); similarity: minus the DTW distance",
    fit_settings=DTWSettings,
    fit=fit_series,
    similarity_settings=NoSettings,
    similarity=dtw_similarity,
    has_features=False,
    features_tag="dtw",
    recognition=Recognition(
        represent,
        distances,
        shape=lambda settings: (settings.model_settings["dtw"].n_frames, len(settings.channels)),
    ),
    describe_fit=lambda models, segments: {"band_radius_frames": models.radius},
    distributes=True,
    candidate_pairs=dtw_candidate_pairs,
)

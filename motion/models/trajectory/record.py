"""Model ``trajectory``: each segment resampled to ``n_frames`` frames, each channel
standardised over the data set (:mod:`motion.data.standardise`), flattened; similarity minus the
Euclidean distance between those vectors, which are also the features of Ward and K-means.

Unlike the DMP weights it keeps where a motion starts and ends, how far it goes and (through
the shape of each channel over normalised time) how it is paced. The library keeps the
per-channel means and scales (its ``standardiser``), so a new recording is treated the same way.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from motion.data.segmentation import Segment
from motion.data.standardise import Standardiser, trajectory_matrix
from motion.models._base import MotionModel, Progress, Similarities, euclidean_recognition
from motion.settings import NoSettings, TrajectorySettings
from motion.similarity.candidate_pairs import CandidatePairs, euclidean_candidate_pairs
from motion.similarity.matrices import negative_euclidean


@dataclass(frozen=True)
class Trajectories:
    """A data set's trajectory vectors: ``features`` (n_segments, n_frames * C), fitted with
    ``settings``."""

    features: np.ndarray
    settings: TrajectorySettings

    def __len__(self) -> int:
        return len(self.features)


def fit_trajectories(
    segments: Sequence[Segment],
    settings: TrajectorySettings,
    channels=(),
    progress: Progress = None,
    upstream=None,
) -> Trajectories:
    """Each segment's standardised trajectory, flattened."""
    standardiser = Standardiser.fit([s.values for s in segments])
    features = trajectory_matrix([s.values for s in segments], standardiser, settings.n_frames)
    return Trajectories(features, settings)


def trajectory_similarity(
    models: Trajectories, segments, settings: NoSettings, progress: Progress = None
) -> Similarities:
    """S: minus the Euclidean distance between the trajectory vectors; the vectors."""
    return Similarities(negative_euclidean(models.features), models.features)


def trajectory_candidate_pairs(
    models: Trajectories, segments, settings: NoSettings, progress: Progress = None
) -> CandidatePairs:
    """The same similarity as :func:`trajectory_similarity`, computed only for the pairs asked
    for (:mod:`motion.similarity.candidate_pairs`); the vectors are their own proxy."""
    return euclidean_candidate_pairs(models.features)


def represent(settings, segment: Segment) -> np.ndarray:
    n_frames = settings.model_settings["trajectory"].n_frames
    return trajectory_matrix([segment.values], settings.standardiser, n_frames)[0]


MODEL = MotionModel(
    id="trajectory",
    description="each segment resampled to n_frames and standardised per channel over the data "
    "set (motion.data.standardise); similarity: minus the Euclidean distance",
    fit_settings=TrajectorySettings,
    fit=fit_trajectories,
    similarity_settings=NoSettings,
    similarity=trajectory_similarity,
    has_features=True,
    features_tag="trajectory",
    recognition=euclidean_recognition(
        "trajectory",
        represent,
        lambda settings: (settings.model_settings["trajectory"].n_frames * len(settings.channels),),
    ),
    describe_fit=lambda models, segments: {"features_per_model": int(models.features.shape[1])},
    candidate_pairs=trajectory_candidate_pairs,
)

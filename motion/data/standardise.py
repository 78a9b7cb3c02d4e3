"""The standardised trajectory of a segment: its frames resampled to a fixed count, each channel
standardised over the data set.

A segment (T, C) in the data's units becomes ``n_frames`` frames equally spaced in normalised
time (linear interpolation over the frame index, so a recording's own timing is ignored and
every segment has the same length), and each channel is shifted and scaled by its mean and
standard deviation over all frames of all segments of the data set (:class:`Standardiser`), so
that channels in metres and in radians weigh alike. Unlike the DMP weights, the result keeps
where a motion starts and ends and how far it goes; unlike DTW, it compares frame k with frame
k only.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Standardiser:
    """Per-channel ``mean`` and ``scale`` (C,) over all frames of a data set's segments; a
    channel that never changes gets scale 1 (it is only shifted)."""

    mean: np.ndarray
    scale: np.ndarray

    @classmethod
    def fit(cls, arrays: Sequence[np.ndarray]) -> Standardiser:
        stacked = np.concatenate(list(arrays))
        scale = stacked.std(axis=0)
        return cls(stacked.mean(axis=0), np.where(scale > 0, scale, 1.0))

    def __call__(self, values: np.ndarray) -> np.ndarray:
        return (values - self.mean) / self.scale


def resample(values: np.ndarray, n_frames: int) -> np.ndarray:
    """``values`` (T, C), T >= 1, linearly interpolated to (n_frames, C) frames equally spaced
    from the first frame to the last."""
    values = np.asarray(values, dtype=float)
    if values.ndim != 2 or len(values) == 0:
        raise ValueError(f"values must be (T, C) with T >= 1, got shape {values.shape}")
    if n_frames < 1:
        raise ValueError(f"n_frames must be >= 1, got {n_frames}")
    if len(values) == 1:
        return np.repeat(values, n_frames, axis=0)
    source = np.linspace(0.0, 1.0, len(values))
    target = np.linspace(0.0, 1.0, n_frames)
    return np.column_stack([np.interp(target, source, channel) for channel in values.T])


def standardised_trajectory(
    values: np.ndarray, standardiser: Standardiser, n_frames: int
) -> np.ndarray:
    """The segment ``values`` (T, C) resampled to (n_frames, C), standardised per channel."""
    return standardiser(resample(values, n_frames))


def trajectory_matrix(
    segments_values: Sequence[np.ndarray], standardiser: Standardiser, n_frames: int
) -> np.ndarray:
    """One row per segment: its standardised trajectory flattened frame by frame,
    (n_segments, n_frames * C)."""
    return np.stack(
        [standardised_trajectory(v, standardiser, n_frames).ravel() for v in segments_values]
    )

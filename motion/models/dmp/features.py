"""DMP feature variants: how a segment becomes a DMP feature vector beyond the paper's weights.

The paper's weights, weights plus start and goal, channels standardised over the data set before
fitting, other numbers of basis functions, the previous ridge, a first-order phase, and the
weights, start, goal and duration as standardised blocks. The DMP model's experiment variants
(``motion.models.dmp.record``) and the experiments (``motion.research.experiments``) read them from
here; this module needs numpy and the DMP fit only (no scikit-learn), so a DMP library loads without
it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from motion.data.segmentation import Segment
from motion.models.dmp.primitive import feature_matrix, fit_dmp
from motion.settings import DMPSettings


@dataclass(frozen=True)
class FeatureVariant:
    """How segments become DMP feature vectors. ``n_basis``, ``ridge``, ``canonical`` None =
    the configured fit's (the ``dmp_models`` settings the run used), so that a variant differs
    from the configured features in its own field only."""

    name: str
    description: str
    n_basis: int | None = None
    ridge: float | None = None
    start_goal: bool = False
    standardise: bool = False
    canonical: str | None = (
        None  # the DMP's phase system (motion.models.dmp.primitive.CANONICAL_SYSTEMS)
    )
    # weights, start, goal and duration as four blocks, each column standardised over the data
    # set and each block weighted equally (see standardised_blocks)
    blocks: bool = False


FEATURE_VARIANTS = (
    FeatureVariant("paper", "DMP weights only (the paper)"),
    FeatureVariant("start-goal", "weights plus start y0 and goal g per channel", start_goal=True),
    FeatureVariant(
        "standardised", "channels standardised over the data set, then weights", standardise=True
    ),
    FeatureVariant("n_basis=5", "weights, 5 basis functions per channel", n_basis=5),
    FeatureVariant("n_basis=20", "weights, 20 basis functions per channel", n_basis=20),
    FeatureVariant("ridge=0.01", "weights fitted with the previous ridge 1e-2", ridge=1e-2),
    FeatureVariant(
        "weights-start-goal-duration",
        "weights, start, goal and duration: each column standardised over the data set, each of "
        "the four blocks weighted equally",
        blocks=True,
    ),
    FeatureVariant(
        "first-order",
        "weights of a DMP with a first-order exponential phase, f gated by x",
        canonical="first-order",
    ),
    FeatureVariant(
        "first-order, n_basis=5",
        "first-order phase, 5 basis functions per channel",
        n_basis=5,
        canonical="first-order",
    ),
)
VARIANTS_BY_NAME = {variant.name: variant for variant in FEATURE_VARIANTS}


def channel_scaling(segments: Sequence[Segment]) -> tuple[np.ndarray, np.ndarray]:
    """Mean and standard deviation (C,) of every channel over all frames of all segments.

    A channel that never changes gets deviation 1 (it is only shifted).
    """
    frames = np.vstack([segment.values for segment in segments])
    mean, std = frames.mean(axis=0), frames.std(axis=0)
    return mean, np.where(std > 0, std, 1.0)


def variant_fit(variant: FeatureVariant, configured: DMPSettings) -> DMPSettings:
    """The DMP fit settings of ``variant``: its own fields, the ``configured`` ones elsewhere."""
    return DMPSettings(
        n_basis=variant.n_basis or configured.n_basis,
        ridge=configured.ridge if variant.ridge is None else variant.ridge,
        canonical=variant.canonical or configured.canonical,
    )


def variant_features(
    segments: Sequence[Segment], variant: FeatureVariant, configured: DMPSettings | None = None
) -> np.ndarray:
    """The feature matrix (n_segments, d) of ``variant``: C * n_basis weights (+ 2 C), fitted
    with :func:`variant_fit` of the ``configured`` settings (default: the library defaults)."""
    fit = variant_fit(variant, configured or DMPSettings())
    mean, std = channel_scaling(segments) if variant.standardise else (0.0, 1.0)
    models = [
        fit_dmp(
            s.times,
            (s.values - mean) / std,
            n_basis=fit.n_basis,
            ridge=fit.ridge,
            canonical=fit.canonical,
        )
        for s in segments
    ]
    features = feature_matrix(models)
    if variant.blocks:
        return standardised_blocks(
            [
                features,
                np.array([m.y0 for m in models]),
                np.array([m.goal for m in models]),
                np.array([[m.duration] for m in models]),
            ]
        )
    if variant.start_goal:
        ends = np.array([np.concatenate([m.y0, m.goal]) for m in models])
        features = np.hstack([features, ends])
    return features


def standardised_blocks(blocks: Sequence[np.ndarray]) -> np.ndarray:
    """The feature blocks (each (n, d_b)) side by side, each column standardised over the n
    rows (a constant column becomes 0) and each block divided by sqrt(d_b), so that every block
    adds the same expected amount to a squared Euclidean distance however many columns it has
    and whatever its units (metres next to DMP weights: the plain ``start-goal`` variant)."""
    scaled = []
    for block in blocks:
        block = np.asarray(block, dtype=float)
        std = block.std(axis=0)
        z = (block - block.mean(axis=0)) / np.where(std > 0, std, 1.0)
        scaled.append(z / np.sqrt(block.shape[1]))
    return np.hstack(scaled)

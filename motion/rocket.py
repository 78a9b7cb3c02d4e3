"""Random-convolution features of standardised trajectories (MiniRocket), reduced by PCA.

A segment (T, C) becomes its standardised trajectory (:mod:`motion.trajectory`: ``n_frames``
frames, each channel standardised over the data set), then MiniRocket's features (Dempster,
Schmidt & Webb 2021, multivariate version, sktime's implementation): ``n_kernels`` rounded down
to a multiple of 84 proportion-of-positive-values features, from 84 fixed kernels of length 9
at several dilations, each on a random combination of channels with a bias drawn from the
training data's convolution outputs. The features are standardised over the data set and
reduced to ``n_components`` principal components (a number of dimensions, or, below 1, the
share of the variance to keep). R-Clustering (Marco-Blanco & Cuevas 2024) is this recipe with
K-means.

Everything fitted (MiniRocket's channel combinations, dilations and biases; the scaler; the
PCA) is kept as plain arrays in :class:`RocketTransform`, so that an exemplar library stores it
without pickles and turns a new recording into the same features (:meth:`RocketTransform.to_dict`,
:meth:`RocketTransform.from_dict`). Fitting needs sktime and scikit-learn; applying a stored
transform needs only sktime's compiled MiniRocket kernel and numpy.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from motion.trajectory import Standardiser, standardised_trajectory

# MiniRocket's own limits: kernels of length 9 need at least 9 frames, and its kernel count is
# a multiple of 84 (sktime rounds down, with 84 at least)
MIN_FRAMES = 9
KERNELS_PER_SET = 84
MAX_DILATIONS_PER_KERNEL = 32  # sktime's default
_KERNEL_ARRAYS = (
    ("channels_per_combination", np.int32),
    ("channel_indices", np.int32),
    ("dilations", np.int32),
    ("features_per_dilation", np.int32),
    ("biases", np.float32),
)


def series_panel(
    segments_values: Sequence[np.ndarray], standardiser: Standardiser, n_frames: int
) -> np.ndarray:
    """The segments' standardised trajectories as a panel (n, C, n_frames), float32 (the
    layout and type MiniRocket takes)."""
    if n_frames < MIN_FRAMES:
        raise ValueError(f"MiniRocket needs at least {MIN_FRAMES} frames, n_frames is {n_frames}")
    return np.stack(
        [standardised_trajectory(v, standardiser, n_frames).T for v in segments_values]
    ).astype(np.float32)


@dataclass(frozen=True)
class RocketTransform:
    """A fitted feature transform: MiniRocket's ``kernels`` (name -> array, see
    :data:`_KERNEL_ARRAYS`), then ``(x - feature_mean) / feature_scale`` (per raw feature),
    then ``(x - pca_mean) @ components.T``; ``components`` (d, n_raw)."""

    kernels: dict[str, np.ndarray]
    feature_mean: np.ndarray
    feature_scale: np.ndarray
    pca_mean: np.ndarray
    components: np.ndarray

    @property
    def n_raw(self) -> int:
        return int(self.components.shape[1])

    @property
    def n_features(self) -> int:
        return int(self.components.shape[0])

    def raw_features(self, panel: np.ndarray) -> np.ndarray:
        """MiniRocket's features (n, n_raw) of a panel (n, C, T)."""
        from sktime.transformations.rocket._minirocket_multi_numba import _transform_multi

        parameters = tuple(self.kernels[name] for name, _ in _KERNEL_ARRAYS)
        return np.asarray(_transform_multi(np.ascontiguousarray(panel, np.float32), parameters))

    def __call__(self, panel: np.ndarray) -> np.ndarray:
        """The features (n, n_features) of a panel (n, C, T), float64."""
        return self.reduce(self.raw_features(panel))

    def reduce(self, raw: np.ndarray) -> np.ndarray:
        """Raw kernel features (n, n_raw) standardised and projected: (n, n_features)."""
        scaled = (np.asarray(raw, dtype=float) - self.feature_mean) / self.feature_scale
        return (scaled - self.pca_mean) @ self.components.T

    def to_dict(self) -> dict:
        """Plain lists of numbers by name (JSON); :meth:`from_dict` is the inverse, exactly
        (float32 values are doubles in JSON)."""
        return {
            "kernels": {name: self.kernels[name].tolist() for name, _ in _KERNEL_ARRAYS},
            "feature_mean": self.feature_mean.tolist(),
            "feature_scale": self.feature_scale.tolist(),
            "pca_mean": self.pca_mean.tolist(),
            "components": self.components.tolist(),
        }

    @classmethod
    def from_dict(cls, data: dict) -> RocketTransform:
        """The transform of :meth:`to_dict`'s output; ValueError naming the field that is
        missing, not an array of numbers, or of a shape that does not fit the others."""
        kernels = {
            name: _array(data["kernels"], name, kind, "kernels.") for name, kind in _KERNEL_ARRAYS
        }
        transform = cls(
            kernels,
            *(_array(data, name, float) for name in ("feature_mean", "feature_scale", "pca_mean")),
            _array(data, "components", float),
        )
        transform.check()
        return transform

    def check_channels(self, n_channels: int) -> None:
        """ValueError when a kernel reads a channel a recording of ``n_channels`` lacks."""
        highest = int(np.max(self.kernels["channel_indices"], initial=-1))
        if highest >= n_channels:
            raise ValueError(f"kernels read channel {highest}, the library has {n_channels}")

    def check(self) -> None:
        """ValueError naming the array whose shape or values cannot belong to one transform."""
        k = self.kernels
        combinations = len(k["channels_per_combination"])
        if combinations != KERNELS_PER_SET * len(k["dilations"]):
            raise ValueError(
                f"kernels: {combinations} channel combinations for {len(k['dilations'])} "
                f"dilations (needs {KERNELS_PER_SET} per dilation)"
            )
        if len(k["channel_indices"]) != int(np.sum(k["channels_per_combination"])):
            raise ValueError("kernels.channel_indices: not one index per channel of a combination")
        if len(k["features_per_dilation"]) != len(k["dilations"]):
            raise ValueError("kernels.features_per_dilation: not one count per dilation")
        n_raw = KERNELS_PER_SET * int(np.sum(k["features_per_dilation"]))
        if len(k["biases"]) != n_raw:
            raise ValueError(f"kernels.biases: {len(k['biases'])} values for {n_raw} features")
        if np.any(k["channel_indices"] < 0) or np.any(k["dilations"] < 1):
            raise ValueError("kernels: a negative channel index or a dilation below 1")
        if self.components.ndim != 2 or self.components.shape[1] != n_raw:
            raise ValueError(f"components has shape {self.components.shape}, needs (d, {n_raw})")
        for name, size in (("feature_mean", n_raw), ("feature_scale", n_raw), ("pca_mean", n_raw)):
            if np.shape(getattr(self, name)) != (size,):
                raise ValueError(f"{name}: {np.size(getattr(self, name))} values for {size}")
        arrays = [self.feature_mean, self.feature_scale, self.pca_mean, self.components]
        if not all(np.all(np.isfinite(a)) for a in arrays) or not np.all(self.feature_scale > 0):
            raise ValueError("a scaler or PCA value is not finite, or a scale is not > 0")


def _array(data: dict, name: str, dtype, prefix: str = "") -> np.ndarray:
    if name not in data:
        raise ValueError(f"{prefix}{name}: missing")
    try:
        return np.asarray(data[name], dtype=dtype)
    except (TypeError, ValueError):
        raise ValueError(f"{prefix}{name}: not an array of numbers of one shape") from None


def fit_rocket(
    panel: np.ndarray, n_kernels: int, n_components: float, seed: int
) -> tuple[RocketTransform, np.ndarray]:
    """Fit MiniRocket (``n_kernels``, seeded), the scaler and the PCA on ``panel`` (n, C, T):
    the transform and the training features (n, d), d = ``n_components`` when >= 1 (at most
    min(n, n_raw)), else the fewest components that explain that share of the variance.
    Deterministic for the same panel and seed."""
    from sklearn.decomposition import PCA
    from sktime.transformations.rocket._minirocket_multi_numba import _fit_multi

    panel = np.ascontiguousarray(panel, dtype=np.float32)
    if panel.ndim != 3 or panel.shape[2] < MIN_FRAMES:
        raise ValueError(f"panel must be (n, C, T >= {MIN_FRAMES}), got shape {panel.shape}")
    parameters = _fit_multi(panel, n_kernels, MAX_DILATIONS_PER_KERNEL, np.int32(seed))
    kernels = {name: np.asarray(value, dtype=kind) for (name, kind), value in
               zip(_KERNEL_ARRAYS, parameters, strict=True)}  # fmt: skip
    half = RocketTransform(kernels, np.zeros(0), np.ones(0), np.zeros(0), np.zeros((0, 0)))
    raw = half.raw_features(panel).astype(float)
    mean = raw.mean(axis=0)
    scale = raw.std(axis=0)
    scale = np.where(scale > 0, scale, 1.0)  # a feature constant over the data set: only shifted
    # The steps of RocketTransform.reduce, in place where they can be (the same operations on
    # the same numbers, so the same features): at 100,008 segments each (n, n_raw) copy is
    # 1.5 GB, and the copies (raw, scaled, PCA's centred one) took the fit to 9.9 GB.
    scaled = raw - mean
    del raw
    scaled /= scale
    if not np.any(scaled):  # every segment alike: no direction of variance, one zero feature
        transform = RocketTransform(
            kernels, mean, scale, np.zeros(len(mean)), np.zeros((1, len(mean)))
        )
        return transform, (scaled - transform.pca_mean) @ transform.components.T
    wanted = n_components if n_components < 1 else min(int(n_components), *scaled.shape)
    # copy=False: PCA centres `scaled` itself, by its mean (pca.mean_), as reduce would
    pca = PCA(n_components=wanted, svd_solver="full", copy=False).fit(scaled)
    # C order: the projection then takes the same BLAS path as a transform read from a file
    components = np.ascontiguousarray(pca.components_)
    transform = RocketTransform(kernels, mean, scale, np.ascontiguousarray(pca.mean_), components)
    return transform, scaled @ components.T

"""Random-convolution features of standardised trajectories (MiniRocket), reduced by PCA.

A segment (T, C) becomes its standardised trajectory (:mod:`motion.data.standardise`: ``n_frames``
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

That kernel is private to sktime: ``_fit_multi``, ``_transform_multi`` and ``_fit_dilations``
of ``sktime.transformations.rocket._minirocket_multi_numba``, used here only (sktime's
``MiniRocketMultivariate`` estimator cannot be rebuilt from plain arrays, so a stored transform
calls the kernels itself); tests/pipelines/test_private_library_names.py fails if an upgrade
moves them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from motion.data.standardise import Standardiser, standardised_trajectory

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
    # the series length the kernels were fitted on (None in libraries written before it was
    # kept: then only the dilations' consistency with the library's n_frames is checked)
    n_frames: int | None = None

    @property
    def has_variance(self) -> bool:
        """False for the transform of identical training segments (no principal direction:
        every input would map to the same feature vector)."""
        return bool(np.any(self.components))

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
            **({} if self.n_frames is None else {"n_frames": int(self.n_frames)}),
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
            int(_array(data, "n_frames", np.int32)) if "n_frames" in data else None,
        )
        transform.check()
        return transform

    def check_channels(self, n_channels: int) -> None:
        """ValueError when a kernel reads a channel a recording of ``n_channels`` lacks, or a
        combination holds more channels than MiniRocket draws (min(n_channels, 9)) or one
        channel twice."""
        k = self.kernels
        highest = int(np.max(k["channel_indices"], initial=-1))
        if highest >= n_channels:
            raise ValueError(f"kernels read channel {highest}, the library has {n_channels}")
        widest = min(n_channels, 9)
        if np.any(k["channels_per_combination"] < 1) or np.any(
            k["channels_per_combination"] > widest
        ):
            raise ValueError(
                f"kernels.channels_per_combination: each must be 1 .. {widest} "
                f"(min(channels, 9)), found {int(k['channels_per_combination'].min())} .. "
                f"{int(k['channels_per_combination'].max())}"
            )
        ends = np.cumsum(k["channels_per_combination"])
        for number, (end, width) in enumerate(
            zip(ends, k["channels_per_combination"], strict=True)
        ):
            chosen = k["channel_indices"][end - width : end]
            if len(np.unique(chosen)) != len(chosen):
                raise ValueError(f"kernels.channel_indices: combination {number} repeats a channel")

    def check_frames(self, n_frames: int) -> None:
        """ValueError unless the dilations and features per dilation are the ones MiniRocket
        fits for series of ``n_frames`` (sktime's ``_fit_dilations``): a dilation too wide for
        the series, or counts that do not fit the biases, would make the compiled transform
        read outside its arrays."""
        if n_frames < MIN_FRAMES:
            raise ValueError(f"n_frames {n_frames}: MiniRocket needs at least {MIN_FRAMES}")
        if self.n_frames is not None and self.n_frames != n_frames:
            raise ValueError(
                f"the kernels were fitted on {self.n_frames} frames, model_settings.rocket."
                f"n_frames is {n_frames}"
            )
        from sktime.transformations.rocket._minirocket_multi_numba import _fit_dilations

        n_raw = len(self.kernels["biases"])
        dilations, per_dilation = _fit_dilations(n_frames, n_raw, MAX_DILATIONS_PER_KERNEL)
        k = self.kernels
        if not (
            np.array_equal(k["dilations"], dilations)
            and np.array_equal(k["features_per_dilation"], per_dilation)
        ):
            raise ValueError(
                f"kernels.dilations {k['dilations'].tolist()} with features_per_dilation "
                f"{k['features_per_dilation'].tolist()} are not MiniRocket's for {n_frames} "
                f"frames and {n_raw} features ({dilations.tolist()}, {per_dilation.tolist()}): "
                "model_settings.rocket.n_frames or the kernels were changed"
            )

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
        if np.any(k["features_per_dilation"] < 1):
            raise ValueError("kernels.features_per_dilation: a count below 1")
        if not np.all(np.isfinite(k["biases"])):
            raise ValueError("kernels.biases: a value is not finite (in float32)")
        if self.components.ndim != 2 or self.components.shape[1] != n_raw:
            raise ValueError(f"components has shape {self.components.shape}, needs (d, {n_raw})")
        for name, size in (("feature_mean", n_raw), ("feature_scale", n_raw), ("pca_mean", n_raw)):
            if np.shape(getattr(self, name)) != (size,):
                raise ValueError(f"{name}: {np.size(getattr(self, name))} values for {size}")
        arrays = [self.feature_mean, self.feature_scale, self.pca_mean, self.components]
        if not all(np.all(np.isfinite(a)) for a in arrays) or not np.all(self.feature_scale > 0):
            raise ValueError("a scaler or PCA value is not finite, or a scale is not > 0")


def _array(data: dict, name: str, dtype, prefix: str = "") -> np.ndarray:
    """``data[name]`` as an array of ``dtype``: whole numbers (JSON integers, within the
    type's range) for an integer type, numbers for a float type; never booleans or text, and
    nothing truncated or rounded on the way."""
    if not isinstance(data, dict) or name not in data:
        raise ValueError(f"{prefix}{name}: missing")
    try:
        found = np.asarray(data[name])
    except (TypeError, ValueError):
        found = None
    if found is None or found.dtype == object:
        raise ValueError(f"{prefix}{name}: not an array of numbers of one shape")
    if found.dtype.kind in "iuf" and _holds_a_boolean(data[name]):
        raise ValueError(f"{prefix}{name}: holds true/false, not numbers")
    wanted = np.dtype(dtype)
    allowed = "iu" if wanted.kind in "iu" else "iuf"
    if found.size and found.dtype.kind not in allowed:
        what = "whole numbers" if wanted.kind in "iu" else "numbers"
        raise ValueError(f"{prefix}{name}: holds {found.dtype.kind!r}-type values, not {what}")
    if wanted.kind in "iu" and found.size:
        bounds = np.iinfo(wanted)
        if found.min() < bounds.min or found.max() > bounds.max:
            raise ValueError(f"{prefix}{name}: a value outside {wanted.name}'s range")
    with np.errstate(over="ignore"):  # a double beyond float32 becomes inf: checked after
        return found.astype(wanted)


def _holds_a_boolean(value) -> bool:
    """Whether nested lists ``value`` hold a bool (numpy would read True as 1)."""
    if isinstance(value, bool | np.bool_):
        return True
    if isinstance(value, list | tuple):
        return any(_holds_a_boolean(v) for v in value)
    return False


def compile_kernels() -> None:
    """Compile sktime's MiniRocket kernels once, on a tiny panel, so that numba's on-disk cache
    (``cache=True``, beside sktime's modules) holds them: ``make install`` calls it (through
    :func:`motion.kernels.compile_kernels`), and every
    later process (the data sets' processes of ``make run``, the test workers) loads them in
    about a second instead of compiling for 35-60 s each."""
    panel = np.random.default_rng(0).normal(size=(6, 2, 20)).astype(np.float32)
    transform, _ = fit_rocket(panel, KERNELS_PER_SET, 2, seed=0)
    transform(panel)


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
            kernels, mean, scale, np.zeros(len(mean)), np.zeros((1, len(mean))), panel.shape[2]
        )
        return transform, (scaled - transform.pca_mean) @ transform.components.T
    wanted = n_components if n_components < 1 else min(int(n_components), *scaled.shape)
    # copy=False: PCA centres `scaled` itself, by its mean (pca.mean_), as reduce would
    pca = PCA(n_components=wanted, svd_solver="full", copy=False).fit(scaled)
    # C order: the projection then takes the same BLAS path as a transform read from a file
    components = np.ascontiguousarray(pca.components_)
    transform = RocketTransform(
        kernels, mean, scale, np.ascontiguousarray(pca.mean_), components, panel.shape[2]
    )
    return transform, scaled @ components.T

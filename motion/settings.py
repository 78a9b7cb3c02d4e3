"""The settings of every stage: one frozen, validated dataclass per stage, the only place the
default of a setting a user can give is written down, and the defaults the pipeline's research
assets, the library and the server share. (A constant that tunes one module's method, e.g. a
kernel's block size, is named in that module, beside the code it tunes.)

Each field is declared with :func:`setting`: its default, what it means, and its bounds (``ge``,
``gt``, ``lt``) or ``choices``. Creating a settings object checks every field and normalises it
(an int given for a float field becomes a float; a preference given as a number becomes its
text), so a setting that cannot work fails where it is given. The same declarations serve three
readers:

- the library's functions (their keyword defaults are these fields, e.g. ``DMPSettings.n_basis``);
- ``dataset.toml`` ``[defaults]``: every field of the stages a table covers
  (:func:`motion.models.datasets.dataset_tables`) can be given there, anything else is refused
  (:func:`motion.models.datasets.check_dataset_defaults`);
- the Dagster configs, built from the fields by ``assets_defs.config.settings_config``.

Field names are unique across the settings a table covers, except where one name means the same
thing everywhere it appears (``n_runs`` and ``seed`` of the restart-based baselines), so that a
key in ``[defaults]`` always says which setting it sets.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Any


def setting(
    default: Any,
    description: str,
    *,
    ge: float | None = None,
    gt: float | None = None,
    lt: float | None = None,
    choices: tuple[str, ...] | None = None,
):
    """A settings field: ``default``, a one-line ``description`` and its bounds or choices."""
    metadata = {"description": description, "ge": ge, "gt": gt, "lt": lt, "choices": choices}
    return field(default=default, metadata=metadata)


PREFERENCE_MODES = ("median", "min", "silhouette", "merged")
HMM_SCALINGS = ("self-tuning", "none")  # see motion.models.hmm.distance.scale_distances
# Zelnik-Manor & Perona's (2004) local scale of 'self-tuning': each segment's distance to its
# 7th nearest one
SELF_TUNING_NEIGHBOUR = 7
CANONICAL_SYSTEMS = ("second-order", "first-order")  # see motion.models.dmp.primitive
FUSED_NORMALISATIONS = ("median", "rank")  # see motion.models.fused

# The research assets' defaults (not settings of a stage, so no dataset.toml key), kept here so
# that the domain functions and the asset configs share one value each:
SWEEP_POINTS = 80  # log-spaced preferences of a sweep (motion.ap.sweep; preference: silhouette)
SUBSET_FRACTION = 0.7  # share of the segments in each subset of the subset-then-full check
SUBSET_TRIALS = 10  # random subsets of that check
SUBSET_SEED = 0
RESTART_POOL = 200  # single-start K-means / K-medoids runs behind the restart counts
RESTART_TARGET = 0.95  # the share of best-of-r runs that must reach the best objective
RESTART_TRIALS = 200  # repeated best-of-r trials behind the hit rate at r
# the stability check of a label-free choice: AP at the chosen preference on this many random
# subsets of this share of the segments, against the full partition
RESAMPLING_TRIALS = 10
RESAMPLING_FRACTION = 0.8
# Above this many segments the research assets (experiments, restart counts, sweeps with their
# silhouettes, subset checks) run on a seeded sample of this many, and say so: their cost grows
# as n^2 to n^3 times their repetitions (at 2,400 segments the DMP experiments alone took 11
# minutes). Every shipped data set (at most 360 segments) lies below it, so it changes none of
# their results; the main clusterings always see every segment.
RESEARCH_SAMPLE = 500
RESEARCH_SEED = 0
# A label-free preference (median, min, silhouette) that does not grow the number of groups
# with the number of segments (motion.ap.sweep.preference_for_size): above PREFERENCE_SAMPLE
# segments the model's own rule chooses it on a seeded sample of that many, and the value is
# scaled by n / PREFERENCE_SAMPLE. AP's net similarity gains, from splitting a group, about as
# much per member as the split improves, while an exemplar costs the preference once: at a
# fixed preference the count of groups grows with n (blocks x 100, 4 types: 19 groups at the
# median), scaled with n it keeps the sample's balance (benchmarks/results/
# size_invariant_preference.md: rocket 4 groups at 24 .. 9,600 blocks segments; losses there,
# too: trajectory's dense AP at 9,600 did not converge, dmp on a LASA sample of small groups
# merged some). Every shared data set (at most 360 segments) lies below it.
PREFERENCE_SAMPLE = 500
PREFERENCE_SEED = 0
# Leveraged AP, which ap_<model> runs instead of dense AP when dense AP's n x n arrays exceed
# the memory budget (motion.similarity.memory): the first round's candidate exemplars, then at least
# this
# many per cluster found (the rule measured in benchmarks/results/ap_leveraged.md: about 25
# candidates per cluster agree with dense AP at ARI >= 0.9), over this many rounds, seeded.
LEVERAGED_CANDIDATES = 1000
LEVERAGED_PER_CLUSTER = 25
LEVERAGED_ROUNDS = 5
LEVERAGED_SEED = 0
# K-medoids' restarts at size (motion.baselines.clusterers.restarts_for_size): one PAM restart costs
# about
# n^2 (FastPAM1 reads the whole distance matrix per swap), so above KMEDOIDS_FULL_RESTARTS_UP_TO
# segments the restarts are cut to cost what the setting's restarts cost there, but never fewer
# than KMEDOIDS_MIN_RESTARTS (benchmarks/results/size_rules.md). Every shared data set (at most
# 360 segments) lies below it.
KMEDOIDS_FULL_RESTARTS_UP_TO = 2_500
KMEDOIDS_MIN_RESTARTS = 5
# The distance baselines that the rule of benchmarks/baseline_samples.py adopted
# (Baseline.sampled_at_size) run above BASELINE_SAMPLE_ABOVE segments, and on candidate pairs at
# any size, on the research sample (RESEARCH_SAMPLE, RESEARCH_SEED), every other segment given
# the cluster of its nearest sample medoid (motion.baselines.sampled): m^2 + n K distances
# instead of n^2 (at 10,008 segments HAC took 2-7 s, spectral clustering about 30 s, K-medoids
# 17-31 s per model on every pair; benchmarks/results/size_rules.md). The seven shared sets as
# the label-free benchmark reads them lie below it; all 10,992 PenDigits cases lie above.
BASELINE_SAMPLE_ABOVE = 5_000
# Random pairs of distinct segments behind a "median" (or sampled "min") preference where every
# pair is too many to read (leveraged AP, candidate pairs, a dense similarity too big to copy;
# motion.similarity.pair_preference). A sample median's standard error is about 1.25 / sqrt(pairs)
# of the
# similarities' spread: 0.9 % at 20,000. Candidate pairs compute each sampled distance (an
# HMM pair costs milliseconds), so more pairs would cost minutes there.
MEDIAN_PAIRS = 20_000
# The exemplar library: a new segment is novel above NOVELTY_FACTOR x its cluster's reach (the
# largest distance of a member to the exemplar; docs/library.md), and the generation DMPs are
# fitted with their own, small ridge, chosen on the shared data sets (docs/library.md): the
# own-segment reproduction error no longer improves below it, and every weight stays finite.
NOVELTY_FACTOR = 2.0
GENERATION_RIDGE = 1e-3
# The served library's request limits (`make serve`; environment MOTION_SERVE_MAX_FRAMES and
# MOTION_SERVE_MAX_BYTES override them). Recognition costs about 20-25 us a frame on this
# project's 2-core machine and MLflow's parsing as much again (measured on the blocks libraries,
# 2026-12), so 500,000 frames are some 25 s of work: well inside the server's 60 s timeout, and
# 80 minutes of a 100 Hz recording. 100 MiB of JSON hold 1.3 million frames of 3 channels or
# about 200,000 of NATOPS' 24: the byte limit comes first for wide recordings.
SERVE_MAX_FRAMES = 500_000
SERVE_MAX_BYTES = 100 * 2**20
# The segment map of an AP clustering (motion.research.segment_map): classical MDS of at most this
# many
# segments (a seeded sample, exemplars always in it, above it). A picture holds no more points
# that one can tell apart, and the eigenvectors of 2,000 x 2,000 take well under a second.
MAP_SEGMENTS = 2000
MAP_SEED = 0


def limit_from_environment(name: str, default: int, unit: str) -> int:
    """The whole number >= 1 in environment variable ``name`` (blank or unset: ``default``);
    ValueError naming the variable and ``unit`` (e.g. 'frames') otherwise."""
    text = os.environ.get(name, "")
    if not text.strip():
        return default
    try:
        value = int(text)
    except ValueError:
        raise ValueError(f"{name}={text[:40]!r} is not a whole number of {unit}") from None
    if value < 1:
        raise ValueError(f"{name}={value} must be at least 1")
    return value


# Library defaults that differ by model (every other default is one value for all models):
# model id -> {field name: value}, each chosen by a rule stated before it was measured. Since
# issue 48 the rule runs on the seven shared data sets (blocks, LASA, LASA multi, NATOPS,
# RacketSports, GunPoint, the PenDigits sample; benchmarks/results/label_free.md): per model the
# label-free criterion with the smallest mean shortfall against the best ARI at the true K,
# among those never more than 0.05 below the median on any set (reports.verdicts.
# label_free_rule). Issue 36's rule (PREFERENCE_LOSS, PREFERENCE_WIN, on the four sets of
# `make run`) chose silhouette for dtw, rocket and fused too; on the three sets added since, the
# silhouette collapses to a few groups where the median keeps more (dtw -0.133 on GunPoint,
# rocket -0.156 and fused -0.119 on PenDigits), so the median is back for them.
PREFERENCE_LOSS, PREFERENCE_WIN = 0.01, 0.05
MODEL_DEFAULTS: dict[str, dict[str, Any]] = {
    # mean shortfall 0.070 (median 0.117); worst against the median -0.043 on RacketSports
    "trajectory": {"preference": "silhouette"},
    # dmp, hmm, dtw, rocket, fused: the median (every other criterion loses > 0.05 somewhere)
}
# The model whose answer to believe on new data (the headline), chosen by the rule in
# docs/results.md ("Which answer to believe"): the highest mean over the shared data sets of
# (AP at the model's default preference + AP at the true K) / 2, among the models never more
# than HEADLINE_MARGIN below the paper's DMP weights on any set. A library default: a data set
# without labels, or a run of one data set, names the same one.
# Measured on the seven shared sets with the per-model preferences above (benchmarks/results/
# label_free.md): dtw 0.573, rocket 0.571, fused 0.551, trajectory 0.542, dmp 0.445; hmm 0.403
# falls 0.29 below the DMP weights on PenDigits and does not qualify. dtw leads rocket by 0.002:
# the rule's answer, by a margin no wider than the measurement's noise.
HEADLINE_MODEL = "dtw"
HEADLINE_MARGIN = 0.05
# The models' consensus (model_consensus; motion.ap.label_free.model_consensus): one partition per
# stable level of each sweep (False) or every grid point's (True), chosen by the rule stated in
# benchmarks/consensus.py before its seven-set run (benchmarks/results/consensus.md): by level
# qualifies (worst against dmp -0.034) with mean 0.624 (dtw's 0.573); by grid point falls 0.247
# below dmp on LASA multi (2 groups for 9). By grid point finds four clean blobs that by level
# splits into 5 by a lifetime margin of 1e-5 (tests/motion/test_label_free.py).
CONSENSUS_BY_WIDTH = False


def model_default(name: str, fallback: Any, model: str | None) -> Any:
    """The library default of field ``name`` for ``model``'s branch: :data:`MODEL_DEFAULTS`
    where it has one, else ``fallback`` (the field's default)."""
    return MODEL_DEFAULTS.get(model, {}).get(name, fallback) if model else fallback


def check_preference(value: Any) -> str | float:
    """``value`` (text from a config or ``dataset.toml``, or a number) parsed, once, into what
    AP takes: the mode 'median', 'min', 'silhouette' or 'merged' (label-free: see
    :func:`motion.ap.sweep.numeric_preference` and :func:`motion.ap.sweep.merged_by_silhouette`) as
    text, or a finite number as a float; else ValueError."""
    text = str(value).strip()
    if text in PREFERENCE_MODES:
        return text
    try:
        number = float(text)
    except ValueError:
        raise ValueError(
            f"{text!r} is not 'median', 'min', 'silhouette', 'merged' or a number such as '-2.5'"
        ) from None
    if not math.isfinite(number):
        raise ValueError(f"{text!r} is not a finite number")
    return number


def bounds_text(metadata: Mapping) -> str:
    """The bounds or choices of a field as text, e.g. '>= 0.5, < 1' (empty if none)."""
    if metadata.get("choices"):
        return "one of " + ", ".join(repr(c) for c in metadata["choices"])
    bounds = (("ge", ">="), ("gt", ">"), ("lt", "<"))
    return ", ".join(f"{op} {metadata[key]:g}" for key, op in bounds if metadata[key] is not None)


class Settings:
    """Base of the settings dataclasses: validation, resolution from defaults, logging."""

    def __post_init__(self):
        for f in fields(self):
            try:
                value = type(self).checked(f.name, getattr(self, f.name))
            except ValueError as error:
                raise ValueError(f"{f.name} {error}") from None
            object.__setattr__(self, f.name, value)

    @classmethod
    def names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls))

    @classmethod
    def field_info(cls, name: str):
        return next(f for f in fields(cls) if f.name == name)

    @classmethod
    def checked(cls, name: str, value: Any) -> Any:
        """``value`` for field ``name``, normalised; ValueError saying what is wrong."""
        f = cls.field_info(name)
        kind, meta = type(f.default), f.metadata
        if name == "preference":
            return check_preference(value)
        value = getattr(value, "value", value)  # an Enum member from a Dagster config
        if kind is bool:
            if not isinstance(value, bool):
                raise ValueError(f"must be true or false, got {value!r}")
        elif kind in (int, float):
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ValueError(f"must be a number, got {value!r}")
            if not math.isfinite(value):
                raise ValueError(f"must be finite, got {value!r}")
            if kind is int and value != int(value):
                raise ValueError(f"must be a whole number, got {value!r}")
            value = kind(value)
        elif not isinstance(value, str):
            raise ValueError(f"must be text, got {value!r}")
        if meta["choices"] and value not in meta["choices"]:
            raise ValueError(f"must be {bounds_text(meta)}, got {value!r}")
        ok = (
            (meta["ge"] is None or value >= meta["ge"])
            and (meta["gt"] is None or value > meta["gt"])
            and (meta["lt"] is None or value < meta["lt"])
        )
        if not ok:
            raise ValueError(f"must be {bounds_text(meta)}, got {value!r}")
        return value

    @classmethod
    def resolve(cls, defaults: Mapping, model: str | None = None, **given):
        """Settings from ``given`` where not None, else a data set's ``defaults`` (its
        ``[defaults]`` table: the ``model``'s sub-table first), else the library default (the
        model's own, :data:`MODEL_DEFAULTS`, where it has one)."""
        values = {}
        for f in fields(cls):
            value = given.get(f.name)
            fallback = model_default(f.name, f.default, model)
            values[f.name] = (
                value if value is not None else lookup_default(defaults, f.name, fallback, model)
            )
        return cls(**values)

    def params(self) -> dict:
        """Every field by name (for logging and for keyword arguments)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}


@dataclass(frozen=True)
class CaptureSettings(Settings):
    """What the blocking capture check (``recordings_have_enough_frames``) holds every
    recording to, beside the frames each model needs (``MotionModel.min_frames``)."""

    min_frames: int = setting(
        10,
        "fewest frames a recording may have: a DMP of 10 basis functions per channel fitted on "
        "fewer is barely determined (lower it for short series, e.g. PenDigits' 8 points)",
        ge=2,
    )


@dataclass(frozen=True)
class SegmentationSettings(Settings):
    """Displacement ``threshold`` over ``window`` frames; ``min_length`` and ``pad`` in frames."""

    threshold: float = setting(
        0.01, "displacement (channel units) across `window` frames that counts as moving", gt=0
    )
    window: int = setting(5, "frames the displacement is measured across", ge=1)
    min_length: int = setting(10, "shortest segment, frames", ge=2)
    pad: int = setting(3, "frames added before and after each run of moving frames", ge=0)


@dataclass(frozen=True)
class DMPSettings(Settings):
    """The DMP fit of each segment (eqs. 1-3); see :func:`motion.models.dmp.primitive.fit_dmp`."""

    n_basis: int = setting(10, "Gaussian basis functions per channel", ge=1)
    ridge: float = setting(0.1, "relative ridge penalty of the weight fit", ge=0)
    canonical: str = setting(
        "second-order",
        "the phase system: the paper's 'second-order', or 'first-order' (x = exp(-a t / tau), "
        "f gated by x)",
        choices=CANONICAL_SYSTEMS,
    )


@dataclass(frozen=True)
class DMPSimilaritySettings(Settings):
    """How the DMP weight vectors become a similarity."""

    squared: bool = setting(False, "negative squared (not plain) Euclidean distance")


@dataclass(frozen=True)
class HMMSettings(Settings):
    """The Gaussian HMM fit of each segment; see :func:`motion.models.hmm.gaussian_hmm.fit_hmm`."""

    n_states: int = setting(5, "hidden states", ge=1)
    n_iter: int = setting(100, "Baum-Welch iterations at most", ge=1)
    tol: float = setting(1e-2, "log-likelihood gain that counts as converged", gt=0)
    min_covar: float = setting(1e-3, "variance floor (standardised units)", gt=0)
    hmm_seed: int = setting(0, "seed of the Baum-Welch starts", ge=0)

    def fit_options(self) -> dict:
        """Keyword arguments of :func:`motion.models.hmm.gaussian_hmm.fit_hmm` (whose seed is
        ``seed``; here it is
        ``hmm_seed``, as ``seed`` is the restart baselines' in a ``[defaults]`` table)."""
        options = self.params()
        options["seed"] = options.pop("hmm_seed")
        return options

    @classmethod
    def from_fit_options(cls, options: Mapping) -> HMMSettings:
        """The inverse of :meth:`fit_options` (a library file's ``hmm`` table)."""
        given = dict(options)
        if "seed" in given:
            given["hmm_seed"] = given.pop("seed")
        return cls(**given)


@dataclass(frozen=True)
class HMMDistanceSettings(Settings):
    """The Monte-Carlo HMM distance (eq. 4); see
    :func:`motion.models.hmm.distance.distance_matrix`."""

    n_samples: int = setting(1, "sequences sampled per model", ge=1)
    sample_length: int = setting(0, "frames per sampled sequence; 0 = the segment's", ge=0)
    distance_seed: int = setting(0, "seed of the sampled sequences", ge=0)
    scaling: str = setting(
        "self-tuning",
        "'self-tuning': each distance divided by the two segments' local scales (their "
        f"distance to their {SELF_TUNING_NEIGHBOUR}th nearest segment); 'none': the paper's "
        "eq. (4) as it is",
        choices=HMM_SCALINGS,
    )


@dataclass(frozen=True)
class TrajectorySettings(Settings):
    """The standardised trajectory of each segment; see :mod:`motion.data.standardise`."""

    n_frames: int = setting(50, "frames each segment is resampled to", ge=2)


@dataclass(frozen=True)
class DTWSettings(Settings):
    """Multichannel DTW between standardised trajectories; see :mod:`motion.models.dtw.distance`."""

    n_frames: int = setting(50, "frames each segment is resampled to", ge=2)
    band: float = setting(
        0.1, "Sakoe-Chiba band: the largest time shift, as a share of n_frames", ge=0, lt=1
    )


@dataclass(frozen=True)
class RocketSettings(Settings):
    """MiniRocket features of the standardised trajectories; see
    :mod:`motion.models.rocket.minirocket`."""

    n_frames: int = setting(50, "frames each segment is resampled to", ge=9)
    n_kernels: int = setting(
        2000,
        "MiniRocket kernels (features before the PCA; rounded down to a multiple of 84)",
        ge=84,
    )
    n_components: float = setting(
        50.0, "principal components kept; below 1: the share of the variance to keep", gt=0
    )
    rocket_seed: int = setting(0, "seed of the kernels' channel combinations and biases", ge=0)


@dataclass(frozen=True)
class FusedSettings(Settings):
    """How the fused model combines the other models' similarities; see motion.models.fused."""

    normalisation: str = setting(
        "median",
        "'median': each model's distances divided by the median of its off-diagonal ones; "
        "'rank': each replaced by its rank among them (0..1)",
        choices=FUSED_NORMALISATIONS,
    )
    # True by the variant rule (docs/results.md, "Experiment variants": fused with rocket
    # against without, AP at the median and at K: +0.047 on LASA multi, +0.020 on NATOPS, ties)
    with_rocket: bool = setting(
        True,
        "the rocket model's distances among the components (beside dmp, hmm, trajectory, dtw)",
    )


@dataclass(frozen=True)
class APSettings(Settings):
    """Affinity Propagation (defaults: Frey & Dueck's reference implementation)."""

    # parsed once (check_preference): a mode as text, or a float
    preference: str | float = setting(
        "median",
        "'median', 'min', 'silhouette' (the sweep's partition with the highest silhouette, "
        "chosen without labels), 'merged' (AP at the median, its clusters merged exemplar by "
        "exemplar to the highest silhouette) or a number such as '-2.5'",
    )
    damping: float = setting(0.9, "message damping", ge=0.5, lt=1.0)
    max_iter: int = setting(1000, "iterations at most", ge=1)
    convergence_iter: int = setting(
        100, "stop after this many iterations with unchanged exemplars", ge=1
    )
    retry_adaptive: bool = setting(
        True, "repeat a run that did not converge with adaptive damping (at most once)"
    )

    def options(self) -> dict:
        """The message-passing options (everything but the preference) as keyword arguments."""
        return {k: v for k, v in self.params().items() if k != "preference"}


@dataclass(frozen=True)
class KMeansSettings(Settings):
    """K-means on the feature vectors, best of ``n_runs`` restarts."""

    n_runs: int = setting(50, "random restarts; the best one is kept", ge=1)
    init: str = setting("k-means++", "how each restart starts", choices=("k-means++", "random"))
    seed: int = setting(0, "seed of the restarts", ge=0)


@dataclass(frozen=True)
class KMedoidsSettings(Settings):
    """K-medoids (PAM) on the distances, best of ``n_runs`` k-medoids++ starts (fewer above
    KMEDOIDS_FULL_RESTARTS_UP_TO segments: motion.baselines.clusterers.restarts_for_size)."""

    n_runs: int = setting(
        50,
        "random restarts; the best one is kept (above "
        f"{KMEDOIDS_FULL_RESTARTS_UP_TO:,} segments cut to the same cost, at least "
        f"{KMEDOIDS_MIN_RESTARTS})",
        ge=1,
    )
    seed: int = setting(0, "seed of the restarts", ge=0)


@dataclass(frozen=True)
class NoSettings(Settings):
    """For the algorithms that take none (HAC, spectral clustering)."""


# Every model's branch takes these (motion.models.datasets builds the dataset.toml tables from
# them).
BRANCH_SETTINGS = (APSettings, KMedoidsSettings)


def lookup_default(defaults: Mapping, key: str, fallback=None, model: str | None = None):
    """``key`` in a ``[defaults]`` table: its ``model`` sub-table first, then the table itself,
    else ``fallback``."""
    model_defaults = defaults.get(model, {}) if model else {}
    if isinstance(model_defaults, Mapping) and key in model_defaults:
        return model_defaults[key]
    return defaults.get(key, fallback)

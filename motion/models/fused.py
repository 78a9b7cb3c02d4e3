"""Model ``fused``: the other models' similarities combined into one.

Each component's distances D_c = -S_c (off the diagonal) are put on one footing, then averaged:
``normalisation`` 'median' divides D_c by the median of its off-diagonal values; 'rank' replaces
each value by its rank among them, scaled to 0..1. The mean over components is the fused
distance, and minus it the similarity. No single representation wins on every kind of motion
(DMP weights on pen strokes, trajectories and DTW on arm gestures, HMMs on noisy sensor data);
the fusion is meant never to be the worst of its parts. A precomputed distance only: AP, HAC
(but Ward), K-medoids and spectral apply.

At sizes where a component's similarity holds candidate pairs (its distances computed only for
the pairs asked for, :mod:`motion.similarity.candidate_pairs`), the fusion does too
(:func:`fused_candidate_pairs`): each asked pair's distance is every component's distance of
that pair, normalised by the component's distances on a seeded sample of MEDIAN_PAIRS random
pairs (their median, or their empirical distribution for 'rank': the construction the library
recognises with), averaged. So the fused branch runs wherever its components run.

The library recognises with the same construction: each component's library distance from the
new segment to every exemplar, normalised by that component's distances over the training
segments (their median, or their empirical distribution for 'rank', kept as
``FUSION_QUANTILES`` quantiles in the library), averaged.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.stats import rankdata

from motion.data.segmentation import Segment
from motion.models._base import ExperimentVariant, MotionModel, Progress, Recognition, Similarities
from motion.models.dmp.record import MODEL as DMP_MODEL
from motion.models.dtw.record import MODEL as DTW_MODEL
from motion.models.hmm.record import MODEL as HMM_MODEL
from motion.models.rocket.record import MODEL as ROCKET_MODEL
from motion.models.trajectory.record import MODEL as TRAJECTORY_MODEL
from motion.settings import FUSED_NORMALISATIONS, MEDIAN_PAIRS, FusedSettings, NoSettings
from motion.similarity.candidate_pairs import CandidatePairs, trajectory_proxy
from motion.similarity.pair_distances import MatrixPairs
from motion.similarity.pair_preference import random_pair_indices

COMPONENTS = ("dmp", "hmm", "trajectory", "dtw")  # always fused
OPTIONAL = ("rocket",)  # fused when the settings say so (FusedSettings.with_rocket)
# The models it fuses, by id (imported as modules, not through the registry, which lists this
# model too). A test checks that they are the registry's.
COMPONENT_MODELS = {
    model.id: model for model in (DMP_MODEL, HMM_MODEL, TRAJECTORY_MODEL, DTW_MODEL, ROCKET_MODEL)
}
FUSION_QUANTILES = 101  # 0 %, 1 %, ..., 100 % of each component's training distances


@dataclass(frozen=True)
class Fusion:
    """The fused model of a data set: ``components`` the model ids, ``raw`` each one's
    distances as its similarity gave them, in the order of ``components``: (n, n), or the
    component's :class:`CandidatePairs` where its similarity holds candidate pairs (its
    distances minus its similarities, computed as they are asked for); ``settings``;
    ``unused`` {model id: raw distances} of the optional components the settings leave out
    (kept for the experiment variant that fuses them)."""

    components: tuple[str, ...]
    raw: tuple[np.ndarray | CandidatePairs, ...]
    settings: FusedSettings
    unused: dict[str, np.ndarray | CandidatePairs] = field(default_factory=dict)

    @property
    def distances(self) -> tuple[np.ndarray, ...]:
        """Each component's distances after the ``normalisation`` (dense components only)."""
        return tuple(normalised(d, self.normalisation) for d in self.raw)

    @property
    def normalisation(self) -> str:
        return self.settings.normalisation

    @property
    def dense(self) -> bool:
        """Whether every component's distances are a matrix (False: one holds candidate
        pairs, and so does the fused similarity, :func:`fused_candidate_pairs`)."""
        return not self.pending

    @property
    def pending(self) -> list[str]:
        """The components whose similarity holds candidate pairs."""
        everything = {**dict(zip(self.components, self.raw, strict=True)), **self.unused}
        return [model for model, d in everything.items() if isinstance(d, CandidatePairs)]

    def __len__(self) -> int:
        return int(self.raw[0].shape[0]) if self.raw else 0

    def subset(self, indices: np.ndarray) -> Fusion:
        """The fusion of the segments at ``indices`` (m,): each component's raw distances
        (m, m) (of candidate pairs: computed here), normalised anew on them (the median or the
        ranks of a random sample are those of the whole, up to sampling noise)."""
        indices = np.asarray(indices, dtype=int)
        return replace(
            self,
            raw=tuple(_square(d, indices) for d in self.raw),
            unused={model: _square(d, indices) for model, d in self.unused.items()},
        )

    def with_settings(self, settings: FusedSettings) -> Fusion:
        """The same components' raw distances fused with other ``settings`` (KeyError when
        they fuse a component whose distances this fusion does not hold)."""
        raw = {**dict(zip(self.components, self.raw, strict=True)), **self.unused}
        components = components_of(settings)
        unused = {model: d for model, d in raw.items() if model not in components}
        return Fusion(components, tuple(raw[c] for c in components), settings, unused)


def _square(distances: np.ndarray | CandidatePairs, indices: np.ndarray) -> np.ndarray:
    """The (m, m) distances among the segments at ``indices`` (m,)."""
    if isinstance(distances, CandidatePairs):
        return -distances.block(indices, indices)
    return distances[np.ix_(indices, indices)]


def normalised(distances: np.ndarray, normalisation: str) -> np.ndarray:
    """``distances`` (n, n) on a common footing (see the module docstring); diagonal 0."""
    n = len(distances)
    off = ~np.eye(n, dtype=bool)
    if normalisation == "median":
        scale = np.median(np.abs(distances[off])) if n > 1 else 1.0
        result = distances / (scale if scale > 0 else 1.0)
    elif normalisation == "rank":
        upper = np.triu_indices(n, 1)
        ranks = np.zeros_like(distances, dtype=float)
        if len(upper[0]):
            ranks[upper] = rankdata(distances[upper]) / len(upper[0])
        result = ranks + ranks.T
    else:
        raise ValueError(f"normalisation must be 'median' or 'rank', got {normalisation!r}")
    result = np.array(result, dtype=float)
    np.fill_diagonal(result, 0.0)
    return result


def components_of(settings: FusedSettings) -> tuple[str, ...]:
    """The model ids a fusion with ``settings`` averages."""
    return COMPONENTS + (OPTIONAL if settings.with_rocket else ())


def fit_fusion(
    segments: Sequence[Segment],
    settings: FusedSettings,
    channels=(),
    progress: Progress = None,
    upstream: Mapping | None = None,
) -> Fusion:
    """The components' raw distances, from ``upstream`` {model id: Similarity} (the segments
    in the same order as ``segments``): -S where S is a matrix, the candidate pairs themselves
    where it holds those; an optional component the settings leave out is kept aside when
    ``upstream`` has it."""
    upstream = upstream or {}
    components = components_of(settings)
    missing = [c for c in components if c not in upstream]
    if missing:
        raise ValueError(f"the fused model needs the similarities of {list(missing)}")
    ids = [s.segment_id for s in segments]
    parts = {}
    for component in [*components, *(c for c in OPTIONAL if c in upstream)]:
        if component in parts:
            continue
        similarity = upstream[component]
        if similarity.segment_ids != ids:
            raise ValueError(f"{component}_similarity holds other segments than `segments`")
        if not similarity.dense:
            parts[component] = similarity.matrix
            continue
        distances = -np.asarray(similarity.matrix, dtype=float)
        np.fill_diagonal(distances, 0.0)
        parts[component] = distances
    unused = {model: d for model, d in parts.items() if model not in components}
    return Fusion(components, tuple(parts[c] for c in components), settings, unused)


def fused_similarity(
    models: Fusion, segments, settings: NoSettings, progress: Progress = None
) -> Similarities:
    """S: minus the mean of the components' normalised distances (every pair: ValueError
    naming them when a component holds candidate pairs)."""
    if not models.dense:
        raise ValueError(
            f"{', '.join(f'{c}_similarity' for c in models.pending)} hold(s) candidate pairs "
            f"(n = {len(models):,}), and fused_similarity with pairs 'all' needs every pair of "
            "its components: give fused_similarity pairs 'candidates' or 'auto' (or its "
            "components pairs 'all', if their dense similarities fit the memory budget)"
        )
    return Similarities(-np.mean(np.stack(models.distances), axis=0))


class FusedPairDistances:
    """The fused distance for asked pairs (a
    :class:`motion.similarity.pair_distances.PairDistances`): the mean over ``sources`` (one
    PairDistances per component, -S of its similarity) of each component's distances put on the
    footing of its ``quantiles`` (:func:`normalise_distances`: over their median, or for 'rank'
    the share of the sampled distances below)."""

    def __init__(self, sources: Sequence, quantiles: Sequence[np.ndarray], normalisation: str):
        if normalisation not in FUSED_NORMALISATIONS:
            raise ValueError(f"normalisation must be one of {FUSED_NORMALISATIONS}")
        self.sources = tuple(sources)
        self.quantiles = tuple(np.asarray(q, dtype=float) for q in quantiles)
        self.normalisation = normalisation
        self.n = self.sources[0].n

    def _mean(self, parts) -> np.ndarray:
        return np.mean(
            [
                normalise_distances(d, q, self.normalisation)
                for d, q in zip(parts, self.quantiles, strict=True)
            ],
            axis=0,
        )

    def distances(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        fused = self._mean([s.distances(rows, cols) for s in self.sources])
        fused[np.asarray(rows)[:, None] == np.asarray(cols)[None, :]] = 0.0
        return fused

    def pairs(self, i: np.ndarray, j: np.ndarray) -> np.ndarray:
        return np.where(i == j, 0.0, self._mean([s.pairs(i, j) for s in self.sources]))

    def memoise(self, columns: np.ndarray) -> None:
        """Each candidate-pair component's whole ``columns`` into the memo, where they fit
        (:meth:`motion.similarity.candidate_pairs.CandidatePairs.memoise`): the fused branch's
        AP then reads the HMM distances the HMM branch's computed in the same process."""
        for source in self.sources:
            if isinstance(source, _CandidateDistances):
                source.candidates.memoise(columns)


class _CandidateDistances:
    """A component's candidate pairs as the PairDistances of its similarity: -S of the asked
    pairs, after the component's own scaling (the HMM's self-tuning scales)."""

    def __init__(self, pairs: CandidatePairs):
        self.candidates = pairs
        self.n = pairs.n

    def distances(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        return -self.candidates.block(rows, cols)

    def pairs(self, i: np.ndarray, j: np.ndarray) -> np.ndarray:
        return -self.candidates.pair_similarities(i, j)


def _pair_source(distances: np.ndarray | CandidatePairs):
    if isinstance(distances, CandidatePairs):
        return _CandidateDistances(distances)
    return MatrixPairs(distances)


def fused_candidate_pairs(
    models: Fusion, segments, settings: NoSettings, progress: Progress = None, seed: int = 0
) -> CandidatePairs:
    """The fused similarity computed only for the pairs asked for: :class:`FusedPairDistances`
    over the components (candidate pairs or matrices), each normalised by its distances on the
    same ``seed``-ed MEDIAN_PAIRS random pairs; the proxy whose neighbours stand in for the
    nearest by the fused distance: the standardised trajectories
    (:func:`motion.similarity.candidate_pairs.trajectory_proxy`, as for the HMM and DTW)."""
    start = time.perf_counter()
    sources = [_pair_source(d) for d in models.raw]
    i, j = random_pair_indices(len(models), MEDIAN_PAIRS, np.random.default_rng(seed))
    levels = np.linspace(0.0, 1.0, FUSION_QUANTILES)
    quantiles = [np.quantile(np.maximum(s.pairs(i, j), 0.0), levels) for s in sources]
    pairs = FusedPairDistances(sources, quantiles, models.normalisation)
    if progress is not None:
        progress(
            f"fused candidate pairs: {len(i):,} random pairs of {len(sources)} components "
            f"normalised in {time.perf_counter() - start:.1f} s"
        )
    return CandidatePairs(pairs, trajectory_proxy(segments))


def variant_name(settings: FusedSettings) -> str:
    """The experiment rows' name of a fusion with ``settings``, e.g. 'fused, median' or
    'fused, rank, with rocket'."""
    return f"fused, {settings.normalisation}" + (", with rocket" if settings.with_rocket else "")


def variants(segments, similarity, models: Fusion, defaults, progress: Progress = None):
    """The other normalisation of the same components' distances, and the configured
    normalisation with the optional components (rocket) fused or not, the other way round
    from the settings (when the rocket distances are at hand)."""
    if not models.dense:  # candidate pairs, every segment in the experiments: all pairs here
        models = models.subset(np.arange(len(models)))
    others = [replace(models.settings, normalisation=n) for n in FUSED_NORMALISATIONS]
    others.append(replace(models.settings, with_rocket=not models.settings.with_rocket))
    found = []
    for settings in others:
        if settings == models.settings:
            continue
        start = time.perf_counter()
        try:
            other = models.with_settings(settings)
        except KeyError:  # the optional component's distances are not at hand
            continue
        found.append(
            ExperimentVariant(
                variant_name(settings),
                fused_similarity(other, segments, NoSettings()).matrix,
                None,
                {"normalisation": settings.normalisation, "with_rocket": settings.with_rocket},
                time.perf_counter() - start,
            )
        )
    return found


# ---------------------------------------------------------------------------------------------
# Recognition


def _component_models(library):
    return [COMPONENT_MODELS[c] for c in components_of(library.settings.model_settings["fused"])]


def normalise_distances(values: np.ndarray, quantiles: np.ndarray, normalisation: str):
    """Library distances ``values`` of one component on the footing of its training distances
    (their ``quantiles``): over the median, or the share of training distances below."""
    quantiles = np.asarray(quantiles, dtype=float)
    if normalisation == "median":
        median = quantiles[len(quantiles) // 2]
        return values / (median if median > 0 else 1.0)
    return np.interp(values, quantiles, np.linspace(0.0, 1.0, len(quantiles)))


# where prepare leaves a component's library distances of a training segment in its ``known``
# dict, for the spreads' call of :func:`distances` on the same library entries to take (once)
_PREPARED = "library distances of"


def prepare(library, segments: Sequence[Segment], known: Sequence[dict]):
    """The library's settings with each component's distribution of library distances over
    the training segments (every segment to every exemplar). Each segment's (K,) distances
    stay in its ``known`` dict, so that the spreads measured next on the same entries do not
    compute them again (they do not depend on the distribution this adds)."""
    fusion = {}
    for model in _component_models(library):
        values = []
        for segment, k in zip(segments, known, strict=True):
            k[(_PREPARED, model.id)] = model.recognition.distances(library, segment, k)
            values.append(k[(_PREPARED, model.id)])
        fusion[model.id] = np.quantile(
            np.concatenate(values), np.linspace(0.0, 1.0, FUSION_QUANTILES)
        )
    return replace(library.settings, fusion=fusion)


def distances(library, segment: Segment, known: dict) -> np.ndarray:
    normalisation = library.settings.model_settings["fused"].normalisation
    parts = []
    for model in _component_models(library):
        values = known.pop((_PREPARED, model.id), None)
        if values is None:
            values = model.recognition.distances(library, segment, known)
        parts.append(normalise_distances(values, library.settings.fusion[model.id], normalisation))
    return np.mean(parts, axis=0)


MODEL = MotionModel(
    id="fused",
    description="the other models' distances, each normalised (median or rank), averaged",
    fit_settings=FusedSettings,
    fit=fit_fusion,
    similarity_settings=NoSettings,
    similarity=fused_similarity,
    candidate_pairs=fused_candidate_pairs,
    has_features=False,
    features_tag="fused",
    recognition=Recognition(lambda settings, segment: None, distances, prepare),
    uses=COMPONENTS + OPTIONAL,
    library_uses=("hmm",),
    variants=variants,
    variant_name=lambda fit, compare: variant_name(fit),
    describe_fit=lambda models, segments: {
        "components": list(models.components),
        "normalisation": models.normalisation,
    },
)

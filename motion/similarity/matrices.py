"""Similarities between motion models: larger means more alike, as Affinity Propagation wants."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from scipy.spatial.distance import cdist

from motion.data.segmentation import Segmentation, true_labels
from motion.settings import NoSettings, Settings, lookup_default
from motion.similarity.candidate_pairs import CandidatePairs


def negative_euclidean(features: np.ndarray, squared: bool = False) -> np.ndarray:
    """S (n, n) with S[i, j] = -||features[i] - features[j]|| (squared if asked), features (n, d).

    The paper uses the plain (not squared) distance between DMP weight vectors; the diagonal
    is 0 (AP replaces it by the preference).
    """
    features = np.asarray(features, dtype=float)
    if features.ndim != 2:
        raise ValueError(f"features must be (n, d), got shape {features.shape}")
    distances = cdist(features, features, metric="sqeuclidean" if squared else "euclidean")
    np.fill_diagonal(distances, 0.0)
    return -distances


def identical_pairs(S: np.ndarray) -> list[tuple[int, int]]:
    """Index pairs (i, j), i < j, whose similarity is exactly 0: distance 0, identical models.

    Such points get identical AP messages, so AP makes both or neither an exemplar; the
    exemplar refinement then keeps the first in index order (as Frey & Dueck's code does), and
    HAC joins them first. Deterministic, but worth knowing: one of them is redundant.
    """
    S = np.asarray(S)
    rows, cols = np.nonzero(np.triu(S == 0, k=1))
    return list(zip(rows.tolist(), cols.tolist(), strict=True))


@dataclass(frozen=True)
class Similarity:
    """A motion model's similarity matrix with what clustering and evaluation need beside it.

    ``model`` a registry id ("dmp", "hmm", ...); ``matrix`` S (n, n), larger = more alike,
    diagonal 0, or, for a model whose distances are computed only for the pairs asked for (at
    sizes where every pair is too many), a :class:`motion.similarity.candidate_pairs.CandidatePairs`
    (:attr:`dense` False; :meth:`subset` makes a dense sample of it); ``segments`` the n
    segments in S's order (ids, true labels, values for plots, and the segmentation settings);
    ``features`` (n, d) the Euclidean feature vectors where the model has them (DMP weights),
    else None; ``channels`` the data's channel names; ``fit`` the model's fit settings as the
    models were fitted (its ``MotionModel.fit_settings`` class, e.g.
    :class:`motion.settings.DMPSettings`), ``compare`` the similarity's own settings (its
    ``similarity_settings`` class); ``defaults`` the data set's ``[defaults]`` table of
    ``dataset.toml``; ``unscaled_distances`` (n, n) for HMMs the symmetrised eq. (4) distances
    before the setting's scaling (so that the experiments compare scalings without sampling
    again), else None. :attr:`settings` is all of them as flat MLflow params.
    """

    model: str
    matrix: np.ndarray | CandidatePairs
    segments: Segmentation
    features: np.ndarray | None
    channels: tuple[str, ...]
    fit: Settings = field(default_factory=NoSettings)
    compare: Settings = field(default_factory=NoSettings)
    defaults: dict = field(default_factory=dict)
    unscaled_distances: np.ndarray | None = None

    def __setstate__(self, state: dict) -> None:
        # a Similarity pickled by a version whose settings were one dict has no "fit": refuse
        # it while unpickling, where the stored-values reader names the file to rematerialize
        if "fit" not in state:
            raise TypeError("a Similarity stored by an older version (settings as one dict)")
        for name, value in state.items():
            object.__setattr__(self, name, value)

    @property
    def settings(self) -> dict:
        """Every setting that shaped S, as MLflow params: the segmentation's, the fit's, the
        similarity's own (one name per setting across the three)."""
        recorded = getattr(self.segments, "fit_settings", None)  # a plain list records none
        segmentation = recorded() if callable(recorded) else {}
        return {**segmentation, **self.fit.params(), **self.compare.params()}

    def __len__(self) -> int:
        return int(self.matrix.shape[0])

    @property
    def dense(self) -> bool:
        """Whether S is a dense matrix (False: candidate pairs, computed as asked for)."""
        return not isinstance(self.matrix, CandidatePairs)

    @property
    def segment_ids(self) -> list[str]:
        return [s.segment_id for s in self.segments]

    @property
    def true_labels(self) -> np.ndarray | None:
        """The segments' ground-truth labels (n,), or None unless every segment has one."""
        return true_labels(self.segments)

    def default(self, key: str, fallback=None, model: str | None = None):
        """The data set's default for ``key`` (see :meth:`motion.data.capture.Dataset.default`)."""
        return lookup_default(self.defaults, key, fallback, model)

    def subset(self, indices: np.ndarray) -> Similarity:
        """The same similarity restricted to the segments at ``indices`` (m,), in that order:
        S (m, m), the features' and the unscaled distances' rows (and columns) alike. Of
        candidate pairs: the dense S (m, m) of the sample, its m² distances computed."""
        indices = np.asarray(indices, dtype=int)
        square = np.ix_(indices, indices)
        if not self.dense:
            pairs = self.matrix
            unscaled = pairs.unscaled(indices, indices)
            return replace(
                self,
                matrix=pairs.similarities(unscaled, indices, indices),
                segments=_segments_at(self.segments, indices),
                features=None if self.features is None else self.features[indices],
                unscaled_distances=unscaled if pairs.keep_unscaled else None,
            )
        return replace(
            self,
            matrix=self.matrix[square],
            segments=_segments_at(self.segments, indices),
            features=None if self.features is None else self.features[indices],
            unscaled_distances=None
            if self.unscaled_distances is None
            else self.unscaled_distances[square],
        )


def _segments_at(segments, indices: np.ndarray):
    """A :class:`Segmentation` (or a plain sequence of segments) of the segments at
    ``indices``."""
    chosen = tuple(segments[int(i)] for i in indices)
    if isinstance(segments, Segmentation):
        return Segmentation(chosen, segments.settings)
    return list(chosen)


def research_sample(n: int, at_most: int, seed: int) -> np.ndarray | None:
    """The sorted indices (at_most,) of a seeded uniform sample of ``n`` segments when there
    are more than ``at_most``, else None (use them all). The same (n, at_most, seed) always
    gives the same sample."""
    if n <= at_most:
        return None
    rng = np.random.default_rng(seed)
    return np.sort(rng.choice(n, size=at_most, replace=False))

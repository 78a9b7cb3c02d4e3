"""The paper's symmetrised Monte-Carlo distance between Gaussian HMMs
(:mod:`motion.models.hmm.gaussian_hmm`).

Distance, eq. (4) with the sign that makes it a distance: for O sampled from model j,

    D(i, j) = (1/T) [log P(O | lambda_j) - log P(O | lambda_i)]   (>= 0 on average, 0 if i == j)

averaged over ``n_samples`` sequences per model, then symmetrised: (D(i, j) + D(j, i)) / 2.

Every model is sampled once (:func:`motion.models.hmm.gaussian_hmm.sample`), then every sample is
scored under every model by :func:`motion.models.hmm.gaussian_hmm.log_likelihoods`;
:class:`HMMPairDistances` scores only the pairs asked for (candidate pairs).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from motion.models.hmm.gaussian_hmm import HMM, log_likelihoods, sample, to_hmmlearn
from motion.settings import HMM_SCALINGS, SELF_TUNING_NEIGHBOUR, HMMDistanceSettings
from motion.similarity.candidate_pairs import floored_scales
from motion.similarity.parallel import BlockRunner, row_blocks


@dataclass(frozen=True)
class DistanceSamples:
    """The Monte-Carlo material of eq. (4): ``owner[s]`` is the model that generated sequence s,
    ``log_lik[s, m]`` its log-likelihood under model m, ``lengths[s]`` its length T."""

    owner: np.ndarray
    log_lik: np.ndarray
    lengths: np.ndarray


def draw_samples(
    models: list[HMM],
    lengths: list[int],
    n_samples: int,
    seed: int,
) -> list[np.ndarray]:
    """Per model m, ``n_samples`` sequences of length ``lengths[m]``: (n_samples, T_m, D).

    All models are sampled together, one vectorised step per frame (models with different
    numbers of states are sampled one by one).
    """
    rng = np.random.default_rng(seed)
    if len({m.n_states for m in models}) != 1:
        return [sample(m, t, n_samples, rng) for m, t in zip(models, lengths, strict=True)]
    n_models, n_states, length = len(models), models[0].n_states, max(lengths)
    cumulative_start = np.cumsum(np.stack([m.startprob for m in models]), axis=1)  # (M, K)
    cumulative_trans = np.cumsum(np.stack([m.transmat for m in models]), axis=2)  # (M, K, K)
    draws = rng.random((n_models, n_samples, length))
    states = np.empty((n_models, n_samples, length), dtype=int)
    states[..., 0] = (cumulative_start[:, None, :] <= draws[..., 0, None]).sum(-1)
    np.minimum(states[..., 0], n_states - 1, out=states[..., 0])
    which = np.arange(n_models)[:, None]
    for t in range(1, length):
        rows = cumulative_trans[which, states[..., t - 1]]  # (M, n_samples, K)
        states[..., t] = np.minimum((rows <= draws[..., t, None]).sum(-1), n_states - 1)
    means = np.stack([m.means for m in models])[which[..., None], states]  # (M, n, T, D)
    scales = np.sqrt(np.stack([m.variances for m in models]))[which[..., None], states]
    values = means + rng.standard_normal(means.shape) * scales
    return [values[m, :, : lengths[m]] for m in range(n_models)]


# sampled sequences per block when the scoring is sent to a runner (motion.similarity.parallel): a
# block
# is (rows, T, D) floats out and (rows, n) log-likelihoods back
SEQUENCES_PER_BLOCK = 512


def score_samples(
    models: list[HMM],
    samples: list[np.ndarray],
    progress: Callable[[str], None] | None = None,
    runner: BlockRunner | None = None,
) -> DistanceSamples:
    """Score every sampled sequence under every model, grouping sequences by length.

    ``progress`` (optional) gets a message after each group of equal-length sequences (with a
    runner, once at the end). ``runner`` (optional, :mod:`motion.similarity.parallel`): each group's
    sequences in blocks of at most SEQUENCES_PER_BLOCK, every block scored under every model,
    all blocks in one call of the runner (e.g. on Dask workers: the models sent once); the
    same log-likelihoods as in one piece up to rounding in the last bits of the emission
    products (tested: within 1e-12 relative).
    """
    owners = np.repeat(np.arange(len(models)), [len(s) for s in samples])
    sequences = [sequence for group in samples for sequence in group]
    lengths = np.array([len(sequence) for sequence in sequences])
    log_lik = np.empty((len(sequences), len(models)))
    groups = [np.flatnonzero(lengths == length) for length in np.unique(lengths)]
    if runner is not None:
        # every group's blocks in one call: the models go out once and the blocks run at once
        pieces = [
            rows[a:b] for rows in groups for a, b in row_blocks(len(rows), SEQUENCES_PER_BLOCK)
        ]
        blocks = [np.stack([sequences[r] for r in piece]) for piece in pieces]
        for piece, scored in zip(pieces, runner.run(_scored_block, blocks, (models,)), strict=True):
            log_lik[piece] = scored
        if progress is not None:
            progress(f"scored {len(sequences)} sampled sequences in {len(blocks)} blocks")
        return DistanceSamples(owners, log_lik, lengths)
    done = 0
    for rows in groups:
        log_lik[rows] = log_likelihoods(models, np.stack([sequences[r] for r in rows]))
        done += len(rows)
        if progress is not None:
            progress(f"scored {done} of {len(sequences)} sampled sequences under every model")
    return DistanceSamples(owners, log_lik, lengths)


def _scored_block(sequences: np.ndarray, models: list[HMM]) -> np.ndarray:
    """One runner block: log P(sequences[s] | models[m]) (S, M)."""
    return log_likelihoods(models, sequences)


def distance_matrix(material: DistanceSamples, n_models: int) -> np.ndarray:
    """The symmetrised eq. (4) distance (n_models, n_models) from scored samples."""
    per_frame = material.log_lik / material.lengths[:, None]
    # one-sided[i, j] = mean over samples s of model j of (L[s, j] - L[s, i]) / T_s
    own = per_frame[np.arange(len(per_frame)), material.owner]
    counts = np.bincount(material.owner, minlength=n_models)
    sums = np.zeros((n_models, n_models))
    np.add.at(sums, material.owner, own[:, None] - per_frame)  # sums[j, i]
    one_sided = (sums / counts[:, None]).T
    distance = 0.5 * (one_sided + one_sided.T)
    np.fill_diagonal(distance, 0.0)
    return distance


def scale_distances(distances: np.ndarray, scaling: str) -> np.ndarray:
    """``distances`` (n, n) after the HMM distance's ``scaling``: ``"none"`` (the paper's eq.
    (4) as it is) or ``"self-tuning"``: D_ij / sqrt(s_i s_j), s_i the distance from segment i
    to its SELF_TUNING_NEIGHBOUR-th nearest other segment (the local scale of self-tuning
    spectral clustering). The eq. (4) distance grows with how well each model fits its own
    sample, so a few loose models far from everything dominate AP's messages; dividing by
    the local scales puts every neighbourhood on one footing. Symmetric; the diagonal stays 0;
    a segment's neighbours may change order (that is the point: a distance counts relative to
    the density around both segments).

    Either way a distance below 0 becomes 0 first. Eq. (4) estimates a divergence, which is
    never negative; an estimate below 0 (model i explains j's sample better than j's own
    model: near-identical segments and one sampled sequence) is Monte-Carlo noise. Kept, it
    would be a similarity above a segment's own 0, and divided by a near-zero local scale a
    large one: at 2,400 scale segments 0.02 % of the pairs, similarities up to +418 against a
    median of -380, and dense AP did not converge (with them at 0 it does). None of the shipped
    data sets has one."""
    if scaling not in HMM_SCALINGS:
        raise ValueError(f"scaling must be one of {HMM_SCALINGS}, got {scaling!r}")
    distances = np.maximum(distances, 0.0)
    n = len(distances)
    if scaling == "none" or n < 2:
        return distances
    neighbour = min(SELF_TUNING_NEIGHBOUR, n - 1)
    scales = np.sort(distances, axis=1)[:, neighbour]  # column 0 is itself
    scales = floored_scales(scales)  # duplicates take the smallest positive scale
    scaled = distances / np.sqrt(np.outer(scales, scales))
    np.fill_diagonal(scaled, 0.0)
    return scaled


def hmm_distances(
    models: list[HMM],
    lengths: list[int],
    n_samples: int = HMMDistanceSettings.n_samples,
    seed: int = HMMDistanceSettings.distance_seed,
    *,
    sample_length: int = HMMDistanceSettings.sample_length,
    progress: Callable[[str], None] | None = None,
    runner: BlockRunner | None = None,
) -> np.ndarray:
    """D (n, n), the symmetrised eq. (4) distance, with ``n_samples`` sequences drawn from each
    model m, of ``sample_length`` frames (0: ``lengths[m]``, its segment's), scored in batches
    (by ``runner`` where given: :func:`score_samples`).
    ``progress`` (optional) gets a message after each batch."""
    if sample_length:
        lengths = [sample_length] * len(models)
    samples = draw_samples(models, lengths, n_samples, seed)
    scored = score_samples(models, samples, progress=progress, runner=runner)
    return distance_matrix(scored, len(models))


def hmm_distances_naive(models: list[HMM], samples: list[np.ndarray]) -> np.ndarray:
    """The same distance by N^2 calls of hmmlearn's ``score`` on the same samples (reference)."""
    learned = [to_hmmlearn(model) for model in models]
    n = len(models)
    one_sided = np.zeros((n, n))
    for j, group in enumerate(samples):
        for sequence in group:
            own = learned[j].score(sequence)
            for i in range(n):
                one_sided[i, j] += (own - learned[i].score(sequence)) / len(sequence)
        one_sided[:, j] /= len(group)
    distance = 0.5 * (one_sided + one_sided.T)
    np.fill_diagonal(distance, 0.0)
    return distance


OWN_SCORE_BLOCK = 32  # models per block of HMMPairDistances' own scores


class HMMPairDistances:
    """The symmetrised eq. (4) distance for asked pairs only
    (:mod:`motion.similarity.candidate_pairs`): the same sampled sequences as :func:`hmm_distances`
    with the same arguments (so the same distances, up to rounding in the last bits), scored only
    under the models a pair needs.

    ``distances(rows, cols)`` costs (R + C) x n_samples forward passes per row and column
    pair, ``pairs(i, j)`` two per pair and sample."""

    memoised = True  # whole columns kept per process (motion.similarity.column_memo)

    def __init__(
        self,
        models: list[HMM],
        lengths: list[int],
        n_samples: int = HMMDistanceSettings.n_samples,
        seed: int = HMMDistanceSettings.distance_seed,
        *,
        sample_length: int = HMMDistanceSettings.sample_length,
    ):
        if sample_length:
            lengths = [sample_length] * len(models)
        self.models = list(models)
        self.n = len(self.models)
        self.n_samples = n_samples
        self.samples = draw_samples(self.models, lengths, n_samples, seed)
        self.sample_lengths = np.array([s.shape[1] for s in self.samples])
        self.own = self._own_scores()

    def _own_scores(self) -> np.ndarray:
        """(n, n_samples) log P(sample | the model that drew it) per frame. In blocks of
        OWN_SCORE_BLOCK models of one sample length where possible (sorted by it), each
        block's samples under each of its models, of which the diagonal is kept: B x n
        forward passes in all, and one batch per length (at 2,400 segments 1.8 s, against
        12.6 s for blocks of 256 in segment order)."""
        own = np.empty((self.n, self.n_samples))
        by_length = np.argsort(self.sample_lengths, kind="stable")
        for start in range(0, self.n, OWN_SCORE_BLOCK):
            owners = by_length[start : start + OWN_SCORE_BLOCK]
            scored = self._per_frame(owners, owners)  # (B, n_samples, B)
            own[owners] = scored[np.arange(len(owners)), :, np.arange(len(owners))]
        return own

    def _per_frame(self, owners: np.ndarray, model_rows: np.ndarray) -> np.ndarray:
        """(len(owners), n_samples, len(model_rows)): log P(each sample of ``owners`` |
        each model of ``model_rows``) per frame."""
        chosen = [self.models[m] for m in model_rows]
        result = np.empty((len(owners), self.n_samples, len(chosen)))
        lengths = self.sample_lengths[owners]
        for length in np.unique(lengths):
            where = np.flatnonzero(lengths == length)
            sequences = np.concatenate([self.samples[owners[w]] for w in where])
            scored = log_likelihoods(chosen, sequences) / length
            result[where] = scored.reshape(len(where), self.n_samples, len(chosen))
        return result

    def distances(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """D (R, C) between the models ``rows`` and ``cols`` (0 where a row is its column)."""
        rows, cols = np.asarray(rows, int), np.asarray(cols, int)
        # one_sided[i, j]: samples of j under model i; one_sided[j, i]: samples of i under j
        forward = (self.own[cols][:, :, None] - self._per_frame(cols, rows)).mean(axis=1).T
        backward = (self.own[rows][:, :, None] - self._per_frame(rows, cols)).mean(axis=1)
        distance = 0.5 * (forward + backward)
        distance[rows[:, None] == cols[None, :]] = 0.0
        return distance

    def pairs(self, i: np.ndarray, j: np.ndarray) -> np.ndarray:
        """D (P,) for the pairs (i[p], j[p]): the samples of each segment scored under the
        models it is paired with, one batch per segment."""
        i, j = np.asarray(i, int), np.asarray(j, int)
        one_sided = np.zeros((2, len(i)))  # [0]: samples of j under i; [1]: of i under j
        for side, (owner, other) in enumerate(((j, i), (i, j))):
            order = np.argsort(owner, kind="stable")
            starts = np.flatnonzero(np.r_[True, np.diff(owner[order]) != 0])
            for part in np.split(order, starts[1:]):
                who = owner[part[0]]
                scored = self._per_frame(np.array([who]), other[part])[0]  # (n_samples, P')
                one_sided[side, part] = (self.own[who][:, None] - scored).mean(axis=0)
        return np.where(i == j, 0.0, 0.5 * one_sided.sum(axis=0))

"""Gaussian HMMs per segment and the paper's symmetrised Monte-Carlo distance between them.

Models: one ``hmmlearn.hmm.GaussianHMM`` (diagonal covariances, Baum-Welch) per segment, fitted
on values standardised per channel over the whole data set, so that one ``min_covar`` suits
channels in metres and in radians alike and all models live in the same space.

Distance, eq. (4) with the sign that makes it a distance: for O sampled from model j,

    D(i, j) = (1/T) [log P(O | lambda_j) - log P(O | lambda_i)]   (>= 0 on average, 0 if i == j)

averaged over ``n_samples`` sequences per model, then symmetrised: (D(i, j) + D(j, i)) / 2.

Speed: every model is sampled once (vectorised, not hmmlearn's per-step Python ``sample``), then
every sample is scored under every model by :func:`log_likelihoods`, a batched scaled forward
algorithm: emission log-densities for all (frame, model, state) come from two matrix products,
and the log-space forward recursion runs over all (sample, model) pairs at once in a compiled
kernel (:mod:`motion._hmm_kernels`), in blocks of models.
"""

from __future__ import annotations

import logging
import warnings
from collections.abc import Callable
from contextlib import contextmanager
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from motion._hmm_kernels import forward_log_likelihoods
from motion.candidate_pairs import floored_scales
from motion.parallel import BlockRunner, row_blocks
from motion.settings import HMM_SCALINGS, HMMDistanceSettings, HMMSettings
from motion.trajectory import Standardiser  # noqa: F401 - motion.hmm.Standardiser, as before

if TYPE_CHECKING:
    from hmmlearn.hmm import GaussianHMM

LOG_2PI = np.log(2.0 * np.pi)
RETRIES = 5  # Baum-Welch restarts (next seeds) when a fit collapses to NaN parameters


@dataclass(frozen=True)
class HMM:
    """A fitted diagonal Gaussian HMM with K states on D standardised channels.

    ``startprob`` (K,), ``transmat`` (K, K), ``means`` (K, D), ``variances`` (K, D);
    ``iterations`` Baum-Welch iterations run; ``converged`` True only when the log-likelihood
    gain fell below ``tol`` before ``n_iter`` (hmmlearn's own flag is also True when iterations run
    out); ``n_frames`` of the segment; ``warnings`` what hmmlearn or the degeneracy check said;
    ``collapsed_states`` the state counts whose fits all collapsed to NaN before this one (a
    fallback fit with fewer states; empty for a fit with the asked-for ``settings["n_states"]``).
    """

    startprob: np.ndarray
    transmat: np.ndarray
    means: np.ndarray
    variances: np.ndarray
    iterations: int
    converged: bool
    n_frames: int
    log_likelihood: float
    settings: dict
    warnings: tuple[str, ...] = ()
    collapsed_states: tuple[int, ...] = ()

    @property
    def n_states(self) -> int:
        return int(self.means.shape[0])

    def to_dict(self) -> dict:
        """Plain numbers and lists (a library file's ``hmm``), every field by name."""
        return {
            "startprob": self.startprob.tolist(),
            "transmat": self.transmat.tolist(),
            "means": self.means.tolist(),
            "variances": self.variances.tolist(),
            "iterations": self.iterations,
            "converged": self.converged,
            "n_frames": self.n_frames,
            "log_likelihood": self.log_likelihood,
            "settings": self.settings,
            "warnings": list(self.warnings),
            "collapsed_states": list(self.collapsed_states),
        }

    @classmethod
    def from_dict(cls, data: dict) -> HMM:
        """The inverse of :meth:`to_dict` (KeyError, TypeError or ValueError when ``data``
        cannot be one)."""
        return cls(
            startprob=np.asarray(data["startprob"], dtype=float),
            transmat=np.asarray(data["transmat"], dtype=float),
            means=np.asarray(data["means"], dtype=float),
            variances=np.asarray(data["variances"], dtype=float),
            iterations=int(data["iterations"]),
            converged=bool(data["converged"]),
            n_frames=int(data["n_frames"]),
            log_likelihood=float(data["log_likelihood"]),
            settings=dict(data["settings"]),
            warnings=tuple(data["warnings"]),
            collapsed_states=tuple(data["collapsed_states"]),
        )

    def fit_settings(self) -> dict:
        """The settings the HMM was fitted with, named as in :class:`HMMSettings` (for
        logging)."""
        settings = dict(self.settings)
        settings["hmm_seed"] = settings.pop("seed")
        return settings


def free_parameters(n_states: int, n_channels: int) -> int:
    """Free parameters of a diagonal Gaussian HMM: start, transitions, means, variances."""
    k, d = n_states, n_channels
    return (k - 1) + k * (k - 1) + 2 * k * d


def fit_hmm(
    values: np.ndarray,
    *,
    n_states: int = HMMSettings.n_states,
    n_iter: int = HMMSettings.n_iter,
    tol: float = HMMSettings.tol,
    min_covar: float = HMMSettings.min_covar,
    seed: int = HMMSettings.hmm_seed,
) -> HMM:
    """Fit one HMM by Baum-Welch to ``values`` (T, D), already standardised.

    A fit with fewer observed numbers (T * D) than free parameters, or fewer frames than
    states, is kept but flagged in ``warnings`` (it memorises rather than models the motion).

    Baum-Welch can collapse to NaN parameters: a state left with no frames, e.g. in a segment
    whose pose is held (few distinct frames; more states than distinct poses). Each state count
    gets ``RETRIES`` seeds; when all collapse, the next smaller count is fitted, down to one
    state (a single Gaussian, which cannot collapse). Which counts collapsed is kept in
    ``collapsed_states`` and ``warnings``.
    """
    values = np.asarray(values, dtype=float)
    n_frames, n_channels = values.shape
    if n_frames < 2:
        raise ValueError(f"an HMM needs at least 2 frames, got {n_frames}")
    notes, collapsed = [], []
    for states in range(n_states, 0, -1):
        fitted = _fit_states(values, states, n_iter, tol, min_covar, seed, notes)
        if fitted is not None:
            break
        collapsed.append(states)
    else:  # pragma: no cover - one Gaussian state has no transitions to collapse
        raise ValueError(
            f"Baum-Welch gave NaN parameters for every state count from {n_states} to 1 "
            f"({n_frames} frames, {n_channels} channels)"
        )
    model, iterations = fitted
    if collapsed:
        notes.append(
            f"Baum-Welch collapsed with {', '.join(map(str, collapsed))} states "
            f"({RETRIES} seeds each); fitted with {model.n_components}"
        )
    if n_frames < model.n_components:
        notes.append(f"{n_frames} frames for {model.n_components} states")
    n_free = free_parameters(model.n_components, n_channels)
    if n_frames * n_channels < n_free:
        notes.append(f"{n_frames * n_channels} observed values for {n_free} free parameters")
    unused = np.flatnonzero(model.transmat_.sum(axis=1) == 0)
    if unused.size:  # a state Baum-Welch never visits: make it absorbing so rows sum to 1
        transmat = model.transmat_.copy()
        transmat[unused, unused] = 1.0
        model.transmat_ = transmat
        notes.append(f"state(s) {unused.tolist()} never visited (made absorbing)")
    return HMM(
        startprob=model.startprob_.copy(),
        transmat=model.transmat_.copy(),
        means=model.means_.copy(),
        variances=np.asarray(model._covars_).copy(),  # (K, D) for diagonal covariances
        iterations=iterations,
        converged=bool(model.monitor_.converged and iterations < n_iter),
        n_frames=n_frames,
        log_likelihood=float(model.score(values)),
        settings={
            "n_states": n_states,
            "n_iter": n_iter,
            "tol": tol,
            "min_covar": min_covar,
            "seed": seed,
        },
        warnings=tuple(notes),
        collapsed_states=tuple(collapsed),
    )


def _fit_states(values, n_states, n_iter, tol, min_covar, seed, notes):
    """Baum-Welch with ``n_states`` from ``RETRIES`` seeds in turn: the first finite fit and its
    iterations, or None when every seed collapsed. What hmmlearn said goes into ``notes``."""
    # imported here: hmmlearn imports scikit-learn, which only fitting needs (a library that
    # recognises by DMP, trajectory or DTW never loads either)
    from hmmlearn.hmm import GaussianHMM

    for attempt in range(RETRIES):
        candidate = GaussianHMM(
            n_components=n_states,
            covariance_type="diag",
            min_covar=min_covar,
            n_iter=n_iter,
            tol=tol,
            random_state=seed + attempt,
        )
        with warnings.catch_warnings(record=True) as caught, _captured_log("hmmlearn") as logged:
            warnings.simplefilter("always")
            candidate.fit(values)
        if _finite(candidate):
            if attempt:
                notes.append(
                    f"{n_states} states: seed(s) {seed}..{seed + attempt - 1} gave NaN "
                    f"parameters; seed {seed + attempt} did not"
                )
            notes.extend(str(w.message).splitlines()[0] for w in caught)
            notes.extend(logged)
            return candidate, int(candidate.monitor_.iter)
    return None


def _finite(model: GaussianHMM) -> bool:
    parts = (model.startprob_, model.transmat_, model.means_, model._covars_)
    return all(np.all(np.isfinite(part)) for part in parts) and model.startprob_.sum() > 0


@contextmanager
def _captured_log(name: str):
    """Collect what logger ``name`` says (hmmlearn reports fitting trouble by logging)."""
    messages: list[str] = []

    class Collect(logging.Handler):
        def emit(self, record):
            messages.append(record.getMessage().splitlines()[0])

    logger = logging.getLogger(name)
    handler, propagate = Collect(level=logging.WARNING), logger.propagate
    logger.addHandler(handler)
    logger.propagate = False
    try:
        yield messages
    finally:
        logger.removeHandler(handler)
        logger.propagate = propagate


def to_hmmlearn(model: HMM) -> GaussianHMM:
    """The same model as an hmmlearn object (for scoring or sampling with hmmlearn)."""
    from hmmlearn.hmm import GaussianHMM

    hmm = GaussianHMM(n_components=model.n_states, covariance_type="diag", init_params="")
    hmm.n_features = model.means.shape[1]
    hmm.startprob_ = model.startprob
    hmm.transmat_ = model.transmat
    hmm.means_ = model.means
    hmm.covars_ = model.variances
    return hmm


def sample(model: HMM, length: int, n_samples: int, rng: np.random.Generator) -> np.ndarray:
    """``n_samples`` observation sequences (n_samples, length, D) drawn from ``model``."""
    cumulative_start = np.cumsum(model.startprob)
    cumulative_trans = np.cumsum(model.transmat, axis=1)
    states = np.empty((n_samples, length), dtype=int)
    draws = rng.random((n_samples, length))
    states[:, 0] = np.minimum(
        np.searchsorted(cumulative_start, draws[:, 0], side="right"), model.n_states - 1
    )
    for t in range(1, length):
        rows = cumulative_trans[states[:, t - 1]]  # (n_samples, K)
        states[:, t] = np.minimum((rows <= draws[:, t, None]).sum(axis=1), model.n_states - 1)
    noise = rng.standard_normal((n_samples, length, model.means.shape[1]))
    return model.means[states] + noise * np.sqrt(model.variances[states])


# the emission array of one batch (sequences x frames x models x states) stays below this many
# float64 values (64 MiB), whatever the data set: LASA's 182 sequences of 1000 frames under 128
# models of 5 states would otherwise take 0.9 GiB
EMISSION_BATCH_VALUES = 8 * 2**20


def log_likelihoods(models: list[HMM], sequences: np.ndarray, block: int = 128) -> np.ndarray:
    """L (S, M): log P(sequences[s] | models[m]) for S sequences (S, T, D) of equal length T.

    Forward algorithm in log space, vectorised over all (sequence, model) pairs; models are
    taken ``block`` at a time and sequences as many at a time as keep the emission array
    (S', T, block, K) within EMISSION_BATCH_VALUES. The emission log-densities of a batch are
    one matrix product, constants included. Models with different numbers of states (fallback
    fits) are scored group by group.
    """
    state_counts = sorted({m.n_states for m in models})
    if len(state_counts) > 1:
        result = np.empty((len(sequences), len(models)))
        for count in state_counts:
            group = [i for i, m in enumerate(models) if m.n_states == count]
            result[:, group] = log_likelihoods([models[i] for i in group], sequences, block)
        return result
    sequences = np.asarray(sequences, dtype=float)
    n_seq, length, _ = sequences.shape
    flat = sequences.reshape(n_seq * length, -1)
    # o^2, o and 1 side by side (S*T, 2D + 1): with the weights below, one product gives
    # log N(o; mu, diag var) = -0.5 [sum o^2/var - 2 o.mu/var + sum mu^2/var + sum log 2pi var]
    features = np.hstack([flat**2, flat, np.ones((len(flat), 1))])
    result = np.empty((n_seq, len(models)))
    for first in range(0, len(models), block):
        chunk = models[first : first + block]
        means = np.stack([m.means for m in chunk])  # (B, K, D)
        precisions = 1.0 / np.stack([m.variances for m in chunk])
        n_models, n_states, n_channels = means.shape
        constant = (means**2 * precisions).sum(-1) - np.log(precisions).sum(-1)
        weights = -0.5 * np.hstack(
            [
                precisions.reshape(-1, n_channels),
                -2.0 * (means * precisions).reshape(-1, n_channels),
                (constant + n_channels * LOG_2PI).reshape(-1, 1),
            ]
        )  # (B*K, 2D + 1)
        transmat = np.ascontiguousarray(np.stack([m.transmat for m in chunk]))  # (B, K, K)
        with np.errstate(divide="ignore"):  # log(0) = -inf for impossible starts/transitions
            log_trans = np.log(transmat)
            log_start = np.log(np.stack([m.startprob for m in chunk]))
        min_log_trans = np.array([lt[np.isfinite(lt)].min() for lt in log_trans])
        per_batch = max(1, EMISSION_BATCH_VALUES // (length * n_models * n_states))
        for start in range(0, n_seq, per_batch):
            stop = min(n_seq, start + per_batch)
            log_b = features[start * length : stop * length] @ weights.T  # (S'*T, B*K)
            log_b = log_b.reshape(stop - start, length, n_models, n_states)  # no copy
            total = np.empty((n_models, stop - start))
            forward_log_likelihoods(log_b, log_start, transmat, log_trans, min_log_trans, total)
            result[start:stop, first : first + len(chunk)] = total.T
    return result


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


# sampled sequences per block when the scoring is sent to a runner (motion.parallel): a block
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
    runner, once at the end). ``runner`` (optional, :mod:`motion.parallel`): each group's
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


# Zelnik-Manor & Perona's (2004) local scale: each segment's distance to its 7th nearest one
SELF_TUNING_NEIGHBOUR = 7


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
    """The symmetrised eq. (4) distance for asked pairs only (:mod:`motion.candidate_pairs`):
    the same sampled sequences as :func:`hmm_distances` with the same arguments (so the same
    distances, up to rounding in the last bits), scored only under the models a pair needs.

    ``distances(rows, cols)`` costs (R + C) x n_samples forward passes per row and column
    pair, ``pairs(i, j)`` two per pair and sample."""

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

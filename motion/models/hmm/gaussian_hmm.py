"""Gaussian HMMs per segment: fitting, sampling and the batched forward algorithm; the paper's
distance between them is :mod:`motion.models.hmm.distance`.

Models: one ``hmmlearn.hmm.GaussianHMM`` (diagonal covariances, Baum-Welch) per segment, fitted
on values standardised per channel over the whole data set, so that one ``min_covar`` suits
channels in metres and in radians alike and all models live in the same space.

Speed: every model is sampled once (vectorised, not hmmlearn's per-step Python ``sample``), then
every sample is scored under every model by :func:`log_likelihoods`, a batched scaled forward
algorithm: emission log-densities for all (frame, model, state) come from two matrix products,
and the log-space forward recursion runs over all (sample, model) pairs at once in a compiled
kernel (:mod:`motion.models.hmm._kernels`), in blocks of models.
"""

from __future__ import annotations

import logging
import warnings
from contextlib import contextmanager
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from motion.data.standardise import Standardiser  # noqa: F401 - motion.models.hmm.gaussian_hmm.Standardiser, as before
from motion.models.hmm._kernels import forward_log_likelihoods
from motion.settings import HMMSettings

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

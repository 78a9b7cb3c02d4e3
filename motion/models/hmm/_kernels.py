"""Compiled (numba) forward algorithm for many (model, sequence) pairs at once."""

from __future__ import annotations

import math

import numba
import numpy as np
from numba import prange

FAST_PATH_RANGE = -600.0  # log ratio to the best state above which exp() stays a normal float


@numba.njit(parallel=True, cache=True)
def forward_log_likelihoods(  # pragma: no cover - compiled
    log_b, log_start, transmat, log_trans, min_log_trans, out
):
    """out[b, s] = log P(sequence s | model b) by the forward algorithm in log space.

    ``log_b`` (S, T, B, K) emission log-densities, ``log_start`` (B, K), ``transmat`` and
    ``log_trans`` (B, K, K), ``min_log_trans`` (B,) the log of each model's smallest non-zero
    transition probability. For each state j the step is
    log sum_k exp(alpha(k) + log A(k, j)). Fast path: with shift = max_k alpha(k), the sum
    of exp(alpha(k) - shift) A(k, j), exact while j's largest incoming term is within e^-600 of
    the shift (every term that matters is then a normal float). Otherwise (a state reachable
    only from states far less likely than the best one, which the next emissions may still
    favour enormously) the sum is taken around j's own largest term, so that no path is lost
    however unlikely it is.
    """
    n_seq, length, n_models, n_states = log_b.shape
    for pair in prange(n_models * n_seq):
        # consecutive pairs share the sequence: their emissions log_b[s, t, b, :] are adjacent
        s = pair // n_models
        b = pair % n_models
        alpha = np.empty(n_states)
        nxt = np.empty(n_states)
        weights = np.empty(n_states)
        for k in range(n_states):
            alpha[k] = log_start[b, k] + log_b[s, 0, b, k]
        for t in range(1, length):
            shift = -np.inf
            for k in range(n_states):
                if alpha[k] > shift:
                    shift = alpha[k]
            floor = np.inf
            for k in range(n_states):
                weights[k] = math.exp(alpha[k] - shift)
                if alpha[k] > -np.inf and alpha[k] < floor:
                    floor = alpha[k]
            # every term alpha(k) A(k, j) > 0 lies within e^-600 of the shift: no check per state
            all_fast = floor - shift + min_log_trans[b] > FAST_PATH_RANGE
            for j in range(n_states):
                if all_fast:
                    total = 0.0
                    for k in range(n_states):
                        total += weights[k] * transmat[b, k, j]
                    value = math.log(total) + shift if total > 0.0 else -np.inf
                    nxt[j] = value + log_b[s, t, b, j]
                    continue
                top = -np.inf
                for k in range(n_states):
                    v = alpha[k] + log_trans[b, k, j]
                    if v > top:
                        top = v
                if top == -np.inf:
                    value = -np.inf
                elif top - shift > FAST_PATH_RANGE:
                    total = 0.0
                    for k in range(n_states):
                        total += weights[k] * transmat[b, k, j]
                    value = math.log(total) + shift
                else:
                    acc = 0.0
                    for k in range(n_states):
                        acc += math.exp(alpha[k] + log_trans[b, k, j] - top)
                    value = top + math.log(acc)
                nxt[j] = value + log_b[s, t, b, j]
            for k in range(n_states):
                alpha[k] = nxt[k]
        top = -np.inf
        for k in range(n_states):
            if alpha[k] > top:
                top = alpha[k]
        if top == -np.inf:
            out[b, s] = -np.inf
        else:
            acc = 0.0
            for k in range(n_states):
                acc += math.exp(alpha[k] - top)
            out[b, s] = top + math.log(acc)

"""Leveraged AP as the AP policy (:mod:`motion.ap.policy`) runs it where dense AP cannot: on a
similarity whose dense AP (four n x n float64 arrays) exceeds the memory budget, or that holds
candidate pairs only (:mod:`motion.similarity.candidate_pairs`, the columns computed as they
are asked for).

:func:`plan_leveraged_ap` decides, before anything heavy runs, how many candidate exemplars fit
in the budget and which preference to take (a label-free mode resolved without an n x n copy);
:func:`run_leveraged_ap` computes the preference's value and runs the rounds
(:func:`motion.ap.leveraged.leveraged_ap_on`). The policy logs; the asset reports.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from motion.ap.engine import APResult
from motion.ap.leveraged import (
    LeveragedRound,
    MatrixColumns,
    leveraged_ap_on,
    matrix_preference,
)
from motion.ap.preference import Preference
from motion.settings import (
    LEVERAGED_CANDIDATES,
    LEVERAGED_PER_CLUSTER,
    LEVERAGED_ROUNDS,
    LEVERAGED_SEED,
    PREFERENCE_SAMPLE,
    APSettings,
)
from motion.similarity.candidate_pairs import pairs_preference
from motion.similarity.matrices import Similarity
from motion.similarity.memory import (
    DENSE_ARRAYS,
    dense_bytes,
    leveraged_candidates_cap,
    memory_budget,
    size_text,
)


@dataclass(frozen=True)
class LeveragedPlan:
    """What leveraged AP on a similarity will do: ``preference`` the mode it takes
    ('median', 'min') or a number; ``max_candidates`` the most candidate exemplars the memory
    budget allows; ``why`` one line on why leveraged AP runs instead of dense AP; ``log`` the
    lines to log, in order, as (level 'info' or 'warning', text): how a label-free mode was
    resolved, then ``why``."""

    preference: str | float
    max_candidates: int
    why: str
    log: list[tuple[str, str]] = field(default_factory=list)

    @property
    def n_candidates(self) -> int:
        """The first round's candidates: LEVERAGED_CANDIDATES, within the budget."""
        return min(LEVERAGED_CANDIDATES, self.max_candidates)


def plan_leveraged_ap(
    similarity: Similarity,
    ap: APSettings,
    step: str,
    budget: int | None = None,
    why: str | None = None,
) -> LeveragedPlan:
    """The plan of leveraged AP for ``step`` (e.g. ``ap_dmp``) on ``similarity`` with the AP
    settings ``ap``, within ``budget`` bytes (default
    :func:`motion.similarity.memory.memory_budget`);
    ``why`` the reason to give when it is not the budget or candidate pairs.

    A label-free preference is chosen as :func:`motion.ap.sweep.preference_for_size` chooses it
    (above PREFERENCE_SAMPLE segments on a seeded sample, scaled by n / PREFERENCE_SAMPLE);
    ``merged`` merges clusters on every pair's similarity, which leveraged AP does not hold,
    so it runs at the median, unmerged, and says so.
    :class:`motion.similarity.memory.MemoryBudgetError` when not even two candidates fit.
    """
    from motion.ap.sweep import preference_for_size  # the sweep loads scikit-learn

    n = len(similarity)
    cap = leveraged_candidates_cap(step, n, budget, dense_beside=similarity.dense)
    log = []
    asked = Preference.of(ap.preference)
    preference = asked.engine_preference
    if asked.merges:
        text = (
            "preference 'merged' merges clusters on every pair's similarity, which leveraged "
            "AP does not hold: AP at the median, unmerged"
        )
        log.append(("warning", text))
    if asked.label_free and (asked.from_sweep or n > PREFERENCE_SAMPLE):

        def block(indices):
            chosen = np.arange(n) if indices is None else indices
            if similarity.dense:
                S = similarity.matrix
                return S if indices is None else S[np.ix_(indices, indices)]
            return similarity.subset(chosen).matrix

        mode = preference
        sized = preference_for_size(n, block, mode)
        preference = "median" if isinstance(sized.value, str) else sized.value
        if sized.sample is not None:
            log.append(("info", sized.describe(mode)))
        elif sized.choice is not None:
            log.append(
                (
                    "info",
                    f"preference 'silhouette' chosen on all {n} segments: "
                    f"{sized.choice.preference:.4g}",
                )
            )
    if why is None and similarity.dense:
        dense = size_text(dense_bytes(n, DENSE_ARRAYS["ap"]))
        budget_text = size_text(memory_budget() if budget is None else budget)
        why = (
            f"dense AP at n = {n:,} needs about {dense}, over the memory budget of "
            f"{budget_text} per step"
        )
    elif why is None:
        why = f"{step.removeprefix('ap_')}_similarity holds candidate pairs (n = {n:,})"
    text = (
        f"{why}: leveraged AP instead, at least {LEVERAGED_PER_CLUSTER} candidate exemplars "
        f"per cluster, at most {cap:,} (the budget)"
    )
    log.append(("info", text))
    return LeveragedPlan(preference, cap, why, log)


@dataclass(frozen=True)
class LeveragedRun:
    """Leveraged AP's answer: ``result`` the best round's, ``rounds`` every round's summary,
    ``preference`` the number every point took, ``seconds`` the rounds' wall time, ``note``
    one line for the report."""

    result: APResult
    rounds: list[LeveragedRound]
    preference: float
    seconds: float
    on_pairs: bool = False

    @property
    def candidates(self) -> int:
        return max(r.n_candidates for r in self.rounds)

    @property
    def note(self) -> str:
        where = " on candidate pairs" if self.on_pairs else ""
        return f"leveraged AP ({self.candidates:,} candidates, {len(self.rounds)} rounds){where}"


def run_leveraged_ap(similarity: Similarity, plan: LeveragedPlan, ap: APSettings) -> LeveragedRun:
    """The plan run: the preference's value (of MEDIAN_PAIRS random pairs where it is a mode;
    ``min`` of a dense similarity read exactly), then LEVERAGED_ROUNDS rounds, seeded with
    LEVERAGED_SEED. On candidate pairs the pairs are computed as they are asked for (by the
    runner the source is computed by, if any); their last columns are dropped at the end."""
    S = similarity.matrix
    options = {key: ap.params()[key] for key in ("damping", "max_iter", "convergence_iter")}
    if similarity.dense:
        source, value = MatrixColumns(S), matrix_preference(S, plan.preference, LEVERAGED_SEED)
    else:
        source, value = S, pairs_preference(S, plan.preference, seed=LEVERAGED_SEED)
    start = time.perf_counter()
    result, rounds = leveraged_ap_on(
        source,
        value,
        n_candidates=plan.n_candidates,
        n_rounds=LEVERAGED_ROUNDS,
        per_cluster=LEVERAGED_PER_CLUSTER,
        max_candidates=plan.max_candidates,
        rng=np.random.default_rng(LEVERAGED_SEED),
        **options,
    )
    seconds = time.perf_counter() - start
    if not similarity.dense:
        source.drop_cache()  # its last columns: n x m values the report does not need
    return LeveragedRun(result, rounds, value, seconds, on_pairs=not similarity.dense)

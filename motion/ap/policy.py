"""The AP policy: how a similarity is clustered at any size, in one place. The pipeline's
``ap_<model>`` and :func:`motion.library.library_from_dataset` both call :func:`cluster`, so a
library built in Python is the pipeline's at every size.

The cases, in the order :func:`cluster` meets them:

1. The similarity holds candidate pairs, or dense AP's arrays (four n x n) exceed the memory
   budget (:func:`motion.similarity.memory.fits`): leveraged AP
   (:mod:`motion.ap.leveraged_plan`). A level cannot be asked for there (it needs a sweep of the
   dense similarity).
2. Otherwise dense AP at the level's preference (the middle of the sweep's widest run of that
   many clusters, :func:`level_preference`) or the setting's, chosen on a seeded sample and
   scaled by n / the sample above PREFERENCE_SAMPLE segments
   (:func:`motion.ap.sweep.preference_for_size`); warm-started from saved messages where a
   :class:`WarmStarts` is given; at a scaled preference kept out of the degenerate state by a
   ramped restart (:func:`affinity_propagation_for_size`).
3. Dense AP at a scaled preference that does not converge, or that makes every segment an
   exemplar: leveraged AP instead, at that preference's value (the best of its rounds).
4. ``preference = "merged"``: dense AP's clusters merged to the highest silhouette.

What each case did is in the returned :class:`APOutcome`; what a user should read along the
way goes to ``log(level, line)`` as it happens (the asset passes Dagster's log).
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from contextlib import AbstractContextManager, nullcontext
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Protocol

import numpy as np

from motion.ap.engine import (
    RAMP_ITERATIONS,
    AffinityPropagationWarning,
    APResult,
    affinity_propagation,
    all_alike,
)
from motion.ap.leveraged_plan import LeveragedRun, plan_leveraged_ap, run_leveraged_ap
from motion.ap.preference import Preference
from motion.settings import APSettings
from motion.similarity.matrices import Similarity
from motion.similarity.memory import fits

if TYPE_CHECKING:  # the sweep loads scikit-learn, which a library's recognition never needs
    from motion.ap.sweep import MergedChoice

Log = Callable[[str, str], None]  # log(level, line): level 'info' or 'warning'


def _no_log(level: str, line: str) -> None:
    """The default :data:`Log`: says nothing."""


class APPolicyError(ValueError):
    """A request the policy cannot run: a level out of range, or a level where AP runs
    leveraged."""


class WarmStarts(Protocol):
    """Saved AP messages of one clustering (the pipeline's ``resources.ap_messages``, bound to
    a step and a data set); ``settings`` AP's params as run (a change never reuses a file)."""

    def warm_start(
        self, S: np.ndarray, settings: dict
    ) -> tuple[tuple[np.ndarray, np.ndarray], int] | None:
        """The saved messages laid out for ``S`` (n, n) and how many segments they carry
        over, or None (nothing saved for these settings)."""

    def save(self, S: np.ndarray, settings: dict, messages, converged: bool) -> None:
        """Keep this run's ``messages`` for the next run on ``S``."""


@dataclass(frozen=True)
class APOutcome:
    """What :func:`cluster` did. ``result`` the AP result (labels, exemplars, iterations,
    convergence, the preference vector); ``engine`` 'dense' or 'leveraged'; ``ap`` the settings
    it ran with (a level's preference resolved into them); ``preference`` how the preference
    was chosen (its mode: 'level', a setting's mode or 'given'; the value AP took; the size
    factor of a value chosen on a sample; the silhouette choice); dense only: ``merged`` the
    merging, ``warm_carried`` the segments a warm start carried over (None: no warm start);
    leveraged only: ``leveraged`` its run."""

    result: APResult
    engine: str
    ap: APSettings
    preference: Preference
    merged: MergedChoice | None = None
    warm_carried: int | None = None
    leveraged: LeveragedRun | None = None


def level_preference(S: np.ndarray, clusters: int, ap: APSettings) -> float:
    """The preference of the level of ``clusters`` clusters on S (n, n): the middle of the
    preference sweep's widest run of that count (:func:`motion.ap.label_free.levels`; where the
    sweep never gives it, the preference that does, found by bisection)."""
    from motion.ap.label_free import preference_for_level
    from motion.ap.sweep import LABEL_FREE_POINTS, sweep_preferences

    sweep = sweep_preferences(S, LABEL_FREE_POINTS, **ap.options())
    return preference_for_level(S, sweep, clusters, **ap.options())


def cluster(
    similarity: Similarity,
    ap: APSettings,
    *,
    step: str,
    level: int = 0,
    warm_starts: WarmStarts | None = None,
    log: Log = _no_log,
    leveraged_runs_in: Callable[[], AbstractContextManager] = nullcontext,
    budget: int | None = None,
) -> APOutcome:
    """Cluster ``similarity`` with AP by the policy of the module docstring.

    Parameters
    ----------
    similarity : Similarity
        The motion model's similarity: a dense S (n, n) or candidate pairs.
    ap : APSettings
        AP's settings (preference mode or value, damping, iterations).
    step : str
        The step's name in messages (``ap_dmp``).
    level : int, default 0
        AP where it gives this many clusters instead of the setting's preference (0: none).
    warm_starts : WarmStarts, optional
        Saved messages to start dense AP from, and to save this run's to.
    log : callable, optional
        ``log(level, line)`` for what a user should read along the way.
    leveraged_runs_in : callable, optional
        A context manager factory that leveraged AP's rounds run inside (the pipeline's
        sends a candidate-pair similarity's columns to its Dask cluster).
    budget : int, optional
        Bytes one step may use (default :func:`motion.similarity.memory.memory_budget`).

    Returns
    -------
    APOutcome

    Raises
    ------
    APPolicyError
        A level out of range, or asked for where AP runs leveraged.
    motion.similarity.memory.MemoryBudgetError
        Not even leveraged AP fits the budget.
    """
    n = len(similarity)
    if not similarity.dense or not fits("ap", n, budget):
        if level:
            raise APPolicyError(
                f"{step}: level {level} needs the dense similarity and a sweep of it; at "
                f"{n:,} segments AP runs leveraged: give a preference instead"
            )
        return _leveraged(similarity, ap, step, log, leveraged_runs_in, budget)
    at = ap
    if level:
        if not 1 <= level <= n:
            raise APPolicyError(f"{step}: level {level}: the data set has {n} segments")
        value = level_preference(similarity.matrix, level, ap)
        log("info", f"level {level}: preference {value:.4g} (its widest run in the sweep)")
        at = replace(ap, preference=value)
    return _dense(similarity, ap, at, step, level, warm_starts, log, leveraged_runs_in, budget)


def _dense(similarity, ap, at, step, level, warm_starts, log, leveraged_runs_in, budget):
    """Cases 2-4: dense AP with settings ``at`` (``ap`` the settings before a level)."""
    from motion.ap.sweep import merged_by_silhouette, preference_for_size  # scikit-learn

    S = similarity.matrix
    asked = Preference.of(at.preference)
    alike = all_alike(S)
    if alike is not None:
        log(
            "warning",
            f"all {len(S)} segments are alike (every distance is {-alike:g}): one group at "
            f"any preference up to {alike:g}",
        )
    sized = preference_for_size(
        len(S), lambda idx: S if idx is None else S[np.ix_(idx, idx)], at.preference, **at.options()
    )
    value, choice = sized.value, sized.choice
    if sized.sample is not None:
        log("info", sized.describe(at.preference))
    if choice is not None:
        log(
            "info",
            f"preference 'silhouette': {choice.preference:.4g} ({choice.n_clusters} clusters, "
            f"silhouette {choice.silhouette:.3f}, the same count over {choice.range_points} of "
            f"{choice.n_points} sweep points, resampled ARI {choice.stability:.3f})",
        )
    warm = warm_starts.warm_start(S, at.params()) if warm_starts is not None else None
    result = affinity_propagation_for_size(
        S,
        scale=sized.scale,
        **{**at.params(), "preference": value},
        init_messages=warm[0] if warm else None,
        return_messages=warm_starts is not None,
    )
    if warm_starts is not None:
        warm_starts.save(S, at.params(), result.messages, result.converged)
    if result.restarted_after is not None:
        log(
            "info",
            f"dense AP at the size-scaled preference {value:.4g} went degenerate (most "
            f"segments exemplars in its first {result.restarted_after} iterations): started "
            f"again with the preference ramped from the sample's {value / sized.scale:.4g} to "
            f"{value:.4g} over {RAMP_ITERATIONS} iterations: {result.n_iter} iterations, "
            f"{result.n_clusters} clusters",
        )
        warm = None  # the restart began from zero messages: the answer owes nothing to them
    if warm:
        log(
            "info",
            f"warm start from the last run's messages ({warm[1]} of {len(S)} segments "
            f"carried over): {result.n_iter} iterations",
        )
    if sized.sample is not None and (not result.converged or result.n_clusters == len(S)):
        # A preference scaled far below every similarity can leave AP with every segment its
        # own exemplar, oscillating (dtw at 10,008 blocks segments: 10,008 "groups" after both
        # runs; trajectory: 818 s); leveraged AP keeps the best of its rounds (docs/usage.md,
        # "The same groups at any size").
        state = "did not converge" if not result.converged else "made every segment an exemplar"
        log(
            "warning",
            f"dense AP at the size-scaled preference {value:.4g} {state} ({result.n_clusters} "
            f"exemplars of {len(S):,} segments): leveraged AP instead, the best of its rounds",
        )
        # the value dense AP had, not chosen again ('merged': leveraged AP says it runs unmerged)
        chosen = None if asked.merges else value
        return _leveraged(
            similarity, ap, step, log, leveraged_runs_in, budget, f"dense AP {state}", chosen
        )
    _log_convergence(log, result, at.damping)
    merged = None
    if asked.merges:
        merged = merged_by_silhouette(S, result)
        result = merged.result
        log(
            "info",
            f"preference 'merged': AP's {merged.merged_from} clusters at the median merged to "
            f"{merged.n_clusters} (the highest silhouette, {merged.silhouette:.3f})",
        )
    preference = Preference(
        "level" if level else asked.mode, float(result.preference[0]), sized.scale, choice
    )
    return APOutcome(
        result=result,
        engine="dense",
        ap=at,
        preference=preference,
        merged=merged,
        warm_carried=warm[1] if warm else None,
    )


def _leveraged(similarity, ap, step, log, leveraged_runs_in, budget, why=None, chosen=None):
    """Case 1 (and 3, with ``why`` and the ``chosen`` preference value dense AP had)."""
    at = ap if chosen is None else replace(ap, preference=chosen)
    plan = plan_leveraged_ap(similarity, at, step, budget=budget, why=why)
    for level, line in plan.log:
        log(level, line)
    with leveraged_runs_in():
        run = run_leveraged_ap(similarity, plan, ap)
    log("info", f"{run.note} in {run.seconds:.1f} s")
    log(
        "info",
        f"{run.note}: candidates and exemplars per round "
        + ", ".join(f"{r.n_candidates}/{r.n_exemplars}" for r in run.rounds),
    )
    _log_convergence(log, run.result, ap.damping)
    preference = Preference(Preference.of(ap.preference).mode, run.preference)
    return APOutcome(run.result, "leveraged", ap, preference, leveraged=run)


def _log_convergence(log: Log, result: APResult, damping: float) -> None:
    if result.retried:
        log(
            "warning",
            f"AP did not converge at damping {damping}; repeated with adaptive damping: "
            + (
                f"converged at damping {result.damping:g} in {result.n_iter} iterations"
                if result.converged
                else "did not converge either"
            ),
        )
    if not result.converged:
        log(
            "warning",
            f"AP did not converge in {result.n_iter} iterations ({result.n_clusters} "
            "exemplars at the last one): the result is marked non-converged everywhere it is "
            "used; raise max_iter or damping",
        )


def affinity_propagation_for_size(S: np.ndarray, *, scale: float = 1.0, **options) -> APResult:
    """Dense AP at a preference chosen on a sample and scaled by ``scale`` = n / the
    sample's size (:func:`motion.ap.sweep.preference_for_size`), kept out of the degenerate state.

    At ``scale`` 1 this is :func:`affinity_propagation` itself. Above, it runs with
    ``abandon_degenerate``; a run stopped in that state starts again from zero messages with the
    preference ramped from the sample's value (``ramp_scale=scale``), and that run is returned
    with ``restarted_after`` set. A run the guard does not stop is the unguarded run itself.
    Rule 4 of benchmarks/size_rules.py, measured in benchmarks/results/size_rules_ramp.md: at
    10,008 blocks segments trajectory and dtw found the 4 types in about a minute where the
    unguarded run spent 12-14 minutes and ended with every segment an exemplar.

    ``S`` (n, n) and ``options`` as for :func:`affinity_propagation` (not ``ramp_scale`` or
    ``abandon_degenerate``, which this sets).
    """
    if scale <= 1.0:
        return affinity_propagation(S, **options)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", AffinityPropagationWarning)
        first = affinity_propagation(S, abandon_degenerate=True, **options)
    if not first.abandoned:
        for warning in caught:  # the unguarded run's own warnings, passed on
            warnings.warn(warning.message, warning.category, stacklevel=2)
        return first
    abandoned_after = first.n_iter
    del first  # its messages (two n x n arrays) are not kept through the restart
    restart = {**options, "init_messages": None}
    again = affinity_propagation(S, ramp_scale=scale, **restart)
    return replace(again, restarted_after=abandoned_after)

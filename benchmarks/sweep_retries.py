"""Benchmark: the preference sweep with adaptive retries only where its answer can be chosen
(issue 50: the sweeps were the largest kind of step in `make run`).

A sweep point whose AP does not converge in ``max_iter`` iterations is run again from the
start with adaptive damping (``retry_adaptive``). On NATOPS the points with more than n/2
clusters, where nearly every segment is its own exemplar, were 60 % of a sweep's time, most of
it in those retries; and no label-free answer reads them: the silhouette choice, the levels and
the criteria of motion.ap.label_free take partitions of 2 .. n/2 clusters
(SILHOUETTE_MAX_CLUSTERS). ``motion.ap.sweep.SWEEP_RETRY_UP_TO`` retries a point only when its
first run's answer has at most n/2 clusters; None retries every point (before).

The rule, stated before this ran: adopt ``SWEEP_RETRY_UP_TO = SILHOUETTE_MAX_CLUSTERS`` if on
every shared data set (the seven of benchmarks/label_free.py) and every model

1. every sweep point with at most n/2 clusters in either sweep has the same labels in both,
   and the label-free choice (preference, clusters, silhouette, stability), the levels
   (motion.ap.label_free.levels) and the candidates of the label-free criteria
   (motion.ap.label_free.candidates) are equal;
2. the seven sets' sweeps together take at least 15 % less time.

Points with more than n/2 clusters may differ (a run left unconverged instead of retried): the
table counts them.

    NUMBA_NUM_THREADS=1 .venv/bin/python benchmarks/sweep_retries.py [--datasets natops,gunpoint]

One numba thread, as each data set's process has in `make run` (two at once on 2 cores), and so
that the times are not a second thread's waits on a busy machine.

Writes benchmarks/results/sweep_retries.md.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(1, str(ROOT))
from common import write_results  # noqa: E402
from label_free import branch_similarities, parsed, shared_sets_parser  # noqa: E402

from motion.ap import sweep as sweeps  # noqa: E402
from motion.ap.label_free import candidates, levels  # noqa: E402
from motion.ap.sweep_memory import SWEEP_MEMORY  # noqa: E402
from motion.settings import SWEEP_POINTS, APSettings  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results" / "sweep_retries.md"
NEW_RULE = sweeps.SILHOUETTE_MAX_CLUSTERS
GAIN_NEEDED = 0.15


def timed_sweep(S: np.ndarray, truth, retry_up_to: float | None):
    """The sweep of S with ``SWEEP_RETRY_UP_TO = retry_up_to``, computed afresh, and its
    seconds."""
    SWEEP_MEMORY.clear()
    sweeps.SWEEP_RETRY_UP_TO = retry_up_to
    start = time.perf_counter()
    result = sweeps.sweep_preferences(S, SWEEP_POINTS, truth, **APSettings().options())
    return result, time.perf_counter() - start


def compare(before, after, n: int) -> dict:
    """What differs between two sweeps of one S (see the rule in the module docstring)."""
    limit = n * sweeps.SILHOUETTE_MAX_CLUSTERS
    k_before = before.table["n_clusters"].to_numpy()
    k_after = after.table["n_clusters"].to_numpy()
    choosable = (k_before <= limit) | (k_after <= limit)
    same_choosable = all(
        np.array_equal(before.labels[i], after.labels[i]) for i in np.flatnonzero(choosable)
    )
    choice_before, choice_after = before.silhouette, after.silhouette
    same_choice = (choice_before is None and choice_after is None) or (
        choice_before is not None
        and choice_after is not None
        and (choice_before.preference, choice_before.n_clusters, choice_before.range_points)
        == (choice_after.preference, choice_after.n_clusters, choice_after.range_points)
        and np.isclose(choice_before.silhouette, choice_after.silhouette, equal_nan=True)
        and np.isclose(choice_before.stability, choice_after.stability, equal_nan=True)
    )
    same_levels = levels(before).equals(levels(after))
    cands_before, cands_after = candidates(before), candidates(after)
    same_candidates = len(cands_before) == len(cands_after) and all(
        np.array_equal(a.labels, b.labels) for a, b in zip(cands_before, cands_after, strict=True)
    )
    tail_changed = int(np.sum(~choosable & (k_before != k_after)))
    return {
        "choosable_points": int(choosable.sum()),
        "same_choosable": same_choosable,
        "same_choice": same_choice,
        "same_levels": same_levels,
        "same_candidates": same_candidates,
        "tail_points": int((~choosable).sum()),
        "tail_counts_changed": tail_changed,
        "unconverged_after": int((~after.table["converged"]).sum()),
        "unconverged_before": int((~before.table["converged"]).sum()),
    }


def main() -> None:
    args = parsed(shared_sets_parser(__doc__.splitlines()[0]))
    rows = []
    for name, truth, model, S in branch_similarities(args.datasets.split(","), args.cache):
        before, seconds_before = timed_sweep(S, truth, None)
        after, seconds_after = timed_sweep(S, truth, NEW_RULE)
        row = {"data set": name, "model": model, "n": len(S)}
        row.update({"before s": seconds_before, "after s": seconds_after})
        row.update(compare(before, after, len(S)))
        rows.append(row)
        print(row, flush=True)
    write(rows)


def write(rows: list[dict]) -> None:
    import pandas as pd

    frame = pd.DataFrame(rows)
    before, after = frame["before s"].sum(), frame["after s"].sum()
    gain = 1 - after / before
    identical = frame[["same_choosable", "same_choice", "same_levels", "same_candidates"]]
    all_same = bool(identical.to_numpy().all())
    adopted = all_same and gain >= GAIN_NEEDED
    by_set = frame.groupby("data set", sort=False)[["before s", "after s"]].sum()
    notes = [
        "`NUMBA_NUM_THREADS=1 python benchmarks/sweep_retries.py` (one thread, one run, this "
        "project's 2-core machine, one sweep after the other, each computed afresh). The rule "
        "is in the script's docstring, stated before the run.",
        "",
        f"**Sweeps' time, seven sets: {before:.1f} s before, {after:.1f} s after "
        f"({gain:.0%} less; the rule needs {GAIN_NEEDED:.0%}). Every choosable point, label-free "
        f"choice, level and criterion candidate equal on every set and model: "
        f"{'yes' if all_same else 'NO'}. Adopted: {'yes' if adopted else 'no'}.**",
        "",
        "Where not equal: "
        + (
            "; ".join(
                f"{r['data set']} {r['model']} ("
                + ", ".join(c for c in identical.columns if not r[c])
                + " false)"
                for _, r in frame[~identical.all(axis=1)].iterrows()
            )
            or "nowhere"
        )
        + ".",
        "",
        "Per data set (s, before -> after): "
        + "; ".join(
            f"{name} {r['before s']:.1f} -> {r['after s']:.1f}" for name, r in by_set.iterrows()
        )
        + ".",
        "",
        "`tail_points`: points with more than n/2 clusters in both sweeps (never chosen); "
        "`tail_counts_changed`: those whose number of clusters differs (a run left "
        "unconverged instead of retried).",
    ]
    table = frame.to_markdown(index=False, floatfmt=".2f").splitlines()
    title = "The preference sweep: adaptive retries where the answer can be chosen"
    write_results(RESULTS, title, notes, table)


if __name__ == "__main__":
    main()

"""Benchmark: the size rules of the whole pipeline at 10,000 segments (issue 39, item 3).

On the blocks scale data set (``python -m motion.data.blocks OUT --copies N``, 4 true motion types),
for each size and model, with the model's library AP settings and the size-scaled preference
``ap_<model>`` takes (:func:`motion.ap.sweep.preference_for_size`):

- **dense or leveraged AP**: dense AP (the engine of ``ap_<model>`` below the memory budget)
  and leveraged AP (``motion.ap.leveraged_plan``, as ``ap_<model>`` runs it) at the same
  preference value: seconds, clusters, convergence, ARI vs the truth, ARI of one against the
  other;
- **K-medoids' restarts**: best of the setting's 50 k-medoids++ restarts against best of the
  size rule's (:func:`motion.baselines.clusterers.restarts_for_size`), cut at leveraged AP's cluster
  count: seconds, objective, ARI;
- **the other distance baselines' cost**: HAC single, complete, average and spectral clustering,
  seconds each.

The rules, stated before the run (issue 39; the four shared data sets have at most 360 segments,
below every threshold, so they cannot change there):

1. Above ``LEVERAGED_ABOVE`` segments with a size-scaled preference, ``ap_<model>`` runs
   leveraged AP without trying dense AP, if at the sizes above it leveraged AP's ARI vs the
   truth is nowhere more than 0.01 below dense AP's and it is faster.
2. K-medoids takes the size rule's restarts, if its best objective is within 1 % of the best of
   50 and its ARI nowhere more than 0.01 below, on every model measured.

Rule 1 failed at 10,008 (dmp: leveraged ARI 0.577 against dense AP's 0.598) and was not
adopted. In its place, stated before its own run (``--guard-only``):

3. Dense AP at a size-scaled preference is abandoned in the degenerate state (more than half
   of the points exemplars in 50 iterations, at a preference below every point's best
   similarity; ``affinity_propagation(abandon_degenerate=True)``), and ``ap_<model>`` then runs
   leveraged AP at the same value, if the guard stops no run at 2,400 segments and none at
   10,008 where dense AP found groups (so those answers are the unguarded ones), and it stops
   the runs that went degenerate at 10,008 (trajectory, dtw) early.

Rule 3 failed as well (benchmarks/results/size_rules_guard.md: the guard stopped dtw at 2,400
and rocket at 10,008, runs that leave that state for the 4 types): the guard stays off.

A first look (2026-12-23, one run, not a rule): dense AP whose preference starts at the
sample's value (value / scale) and moves geometrically to the scaled value over its first 100
iterations, convergence counted from there, found the 4 types at 10,008 on trajectory (64 s
against 818 s degenerate), dtw (53 s) and rocket (73 s against 123 s), but the DMP weights' ARI
fell to 0.575 against 0.598: ramping every run would lose on dmp. Stated before its own run
(``--ramp-only``):

4. Dense AP at a size-scaled preference runs with the guard of rule 3, and a run the guard
   abandons starts again from zero messages with that ramp (``ramp_scale`` = the preference's
   size factor, over ``RAMP_ITERATIONS`` = 100 iterations, the convergence window; not tuned:
   the first look tried only 50, 100 and 200, the first and last at 2,400 alone); leveraged AP
   only when the restart fails too. A run the guard does not stop is the unguarded run itself.
   Adopted if at 2,400 and 10,008 on rocket, trajectory, dmp and dtw its ARI vs the truth is
   nowhere more than 0.01 below ``ap_<model>``'s answer now (dense AP, then leveraged AP where
   dense AP fails: ``size_rules.md``) and the eight runs take less time in total.

Rule 4 holds and is adopted (benchmarks/results/size_rules_ramp.md): the same ARI on all eight
runs, 380 s for them against about 1,700 s for trajectory and dtw at 10,008 alone before; the
cost is the abandoned iterations where a run would have left the state by itself (rocket at
10,008: 87 s against 57 s).

    .venv/bin/python benchmarks/size_rules.py [--copies 100 417] [--models rocket dmp ...]
        [--skip-dense dtw:10008] [--guard-only | --ramp-only]
        [--results benchmarks/results/size_rules.md]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(1, str(Path(__file__).resolve().parents[1]))
from common import write_results  # noqa: E402

from motion.ap.engine import affinity_propagation  # noqa: E402
from motion.ap.leveraged_plan import plan_leveraged_ap, run_leveraged_ap  # noqa: E402
from motion.ap.policy import affinity_propagation_for_size
from motion.ap.sweep import preference_for_size  # noqa: E402
from motion.baselines import clusterers as baselines  # noqa: E402
from motion.data.blocks import write_blocks  # noqa: E402
from motion.data.metrics import scores  # noqa: E402
from motion.data.segmentation import SegmentationSettings, segment_dataset, true_labels  # noqa: E402
from motion.library.build import segmentation_for  # noqa: E402
from motion.models import MODEL_BY_ID, fit_and_compare  # noqa: E402
from motion.models.datasets import load_dataset  # noqa: E402
from motion.settings import APSettings, KMedoidsSettings  # noqa: E402
from motion.similarity.matrices import Similarity  # noqa: E402

RESULTS = Path(__file__).parent / "results" / "size_rules.md"


def fitted_similarity(folder: Path, model: str):
    """(dense similarity (n, n), segments, true labels, seconds to fit and compare)."""
    dataset = load_dataset(folder)
    segments = segment_dataset(dataset, segmentation_for(dataset) or SegmentationSettings())
    start = time.perf_counter()
    fitted = fit_and_compare(MODEL_BY_ID[model], segments, dataset.defaults, dataset.channels)
    seconds = time.perf_counter() - start
    return fitted[model][1].matrix, segments, true_labels(segments), seconds


def similarities(copies_list, models):
    """For each size (blocks x copies) and model: (model, S, segments, truth, fit seconds),
    the data set written to a temporary folder, each S let go before the next is made."""
    with tempfile.TemporaryDirectory() as tmp:
        for copies in copies_list:
            folder = Path(tmp) / f"blocks_x{copies}"
            write_blocks(folder, copies=copies)
            for model in models:
                yield (model, *fitted_similarity(folder, model))


def ari(labels, truth) -> float:
    return float(scores(labels, truth)["ari"])


def measure(model: str, S, segments, truth, with_dense: bool) -> dict:
    n = len(S)
    ap = APSettings.resolve({}, model)
    start = time.perf_counter()
    sized = preference_for_size(
        n, lambda idx: S if idx is None else S[np.ix_(idx, idx)], ap.preference, **ap.options()
    )
    value = float(sized.value)
    row = {"model": model, "n": n, "preference": value, "choose_s": time.perf_counter() - start}

    similarity = Similarity(model, S, segments, None, ())
    at_value = replace(ap, preference=value)
    plan = plan_leveraged_ap(similarity, at_value, f"ap_{model}")
    start = time.perf_counter()
    leveraged = run_leveraged_ap(similarity, plan, at_value).result
    row.update(
        leveraged_s=time.perf_counter() - start,
        leveraged_clusters=leveraged.n_clusters,
        leveraged_ari=ari(leveraged.labels, truth),
    )
    if with_dense:
        start = time.perf_counter()
        dense = affinity_propagation(S, **{**ap.params(), "preference": value})
        row.update(
            dense_s=time.perf_counter() - start,
            dense_clusters=dense.n_clusters,
            dense_converged=dense.converged,
            dense_ari=ari(dense.labels, truth),
            leveraged_vs_dense=ari(leveraged.labels, dense.labels),
        )

    distances = -np.asarray(S, dtype=float)
    np.fill_diagonal(distances, 0.0)
    k = max(leveraged.n_clusters, 1)
    full_runs = KMedoidsSettings().n_runs
    sized_runs = baselines.restarts_for_size(full_runs, n)
    for label, runs in (("kmedoids_50", full_runs), ("kmedoids_rule", sized_runs)):
        start = time.perf_counter()
        found = baselines.kmedoids(distances, k, n_runs=runs, seed=0)
        row[f"{label}_s"] = time.perf_counter() - start
        row[f"{label}_inertia"] = found.details["inertia"]
        row[f"{label}_ari"] = ari(found.labels, truth)
    row["kmedoids_rule_runs"] = sized_runs
    for method in ("single", "complete", "average"):
        start = time.perf_counter()
        baselines.hac(method, k, distances=distances)
        row[f"hac_{method}_s"] = time.perf_counter() - start
    start = time.perf_counter()
    baselines.spectral(distances, k)
    row["spectral_s"] = time.perf_counter() - start
    return row


def measure_guard(model: str, S, truth) -> dict:
    """Dense AP at the size-scaled preference with the degenerate-state guard
    (``abandon_degenerate``, as ``ap_<model>`` runs it): seconds, clusters, whether it was
    abandoned. A run the guard does not stop is the unguarded run itself (the guard only reads
    the exemplar set): compare its row with the dense row of the same model and size."""
    n = len(S)
    ap = APSettings.resolve({}, model)
    sized = preference_for_size(
        n, lambda idx: S if idx is None else S[np.ix_(idx, idx)], ap.preference, **ap.options()
    )
    start = time.perf_counter()
    guarded = affinity_propagation(
        S, **{**ap.params(), "preference": float(sized.value), "abandon_degenerate": True}
    )
    return {
        "model": model,
        "n": n,
        "preference": float(sized.value),
        "guarded_s": time.perf_counter() - start,
        "guarded_iterations": guarded.n_iter,
        "guarded_clusters": guarded.n_clusters,
        "guarded_converged": guarded.converged,
        "guarded_abandoned": guarded.abandoned,
        "guarded_ari": ari(guarded.labels, truth),
    }


def fails(result, n: int) -> bool:
    """Whether ``ap_<model>`` falls back to leveraged AP after this dense run."""
    return not result.converged or result.n_clusters == n


def measure_ramp(model: str, S, segments, truth, with_unguarded: bool) -> dict:
    """Rule 4: dense AP at the size-scaled preference as ``ap_<model>`` would run it with the
    rule (:func:`motion.ap.policy.affinity_propagation_for_size`), then leveraged AP where it
    fails; and, unless left out, the unguarded dense AP (then leveraged AP where it fails) that
    ``ap_<model>`` runs now. Seconds include the fallback."""
    n = len(S)
    ap = APSettings.resolve({}, model)
    sized = preference_for_size(
        n, lambda idx: S if idx is None else S[np.ix_(idx, idx)], ap.preference, **ap.options()
    )
    value = float(sized.value)
    similarity = Similarity(model, S, segments, None, ())
    at_value = replace(ap, preference=value)

    def with_fallback(result, seconds: float) -> tuple[np.ndarray, float, bool]:
        if not fails(result, n):
            return result.labels, seconds, False
        start = time.perf_counter()
        plan = plan_leveraged_ap(similarity, at_value, f"ap_{model}")
        leveraged = run_leveraged_ap(similarity, plan, at_value).result
        return leveraged.labels, seconds + time.perf_counter() - start, True

    row = {"model": model, "n": n, "preference": value, "scale": sized.scale}
    start = time.perf_counter()
    ruled = affinity_propagation_for_size(
        S, scale=sized.scale, **{**ap.params(), "preference": value}
    )
    labels, seconds, fell_back = with_fallback(ruled, time.perf_counter() - start)
    row.update(
        rule_s=seconds,
        rule_iterations=ruled.n_iter,
        rule_restarted_after=ruled.restarted_after,
        rule_dense_clusters=ruled.n_clusters,
        rule_dense_converged=ruled.converged,
        rule_fallback=fell_back,
        rule_clusters=len(np.unique(labels)),
        rule_ari=ari(labels, truth),
    )
    if with_unguarded:
        start = time.perf_counter()
        now = affinity_propagation(S, **{**ap.params(), "preference": value})
        now_labels, seconds, fell_back = with_fallback(now, time.perf_counter() - start)
        row.update(
            now_s=seconds,
            now_iterations=now.n_iter,
            now_fallback=fell_back,
            now_clusters=len(np.unique(now_labels)),
            now_ari=ari(now_labels, truth),
            rule_vs_now=ari(labels, now_labels),
        )
    return row


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--copies", type=int, nargs="+", default=[100, 417])
    parser.add_argument("--models", nargs="+", default=["rocket", "trajectory", "dmp", "dtw"])
    parser.add_argument(
        "--skip-dense", nargs="*", default=[], help="MODEL:N pairs whose dense AP is left out"
    )
    parser.add_argument(
        "--guard-only",
        action="store_true",
        help="only dense AP with the degenerate-state guard (rule 3 of the docstring)",
    )
    parser.add_argument(
        "--ramp-only",
        action="store_true",
        help="only dense AP with the guard and the ramped restart (rule 4 of the docstring)",
    )
    parser.add_argument("--results", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    if args.guard_only:
        return guard_main(args)
    if args.ramp_only:
        return ramp_main(args)
    skip = {tuple(item.split(":")) for item in args.skip_dense}

    rows = []
    for model, S, segments, truth, fit_s in similarities(args.copies, args.models):
        with_dense = (model, str(len(S))) not in skip
        row = {**measure(model, S, segments, truth, with_dense), "similarity_s": fit_s}
        print(row, flush=True)
        rows.append(row)
    table = pd.DataFrame(rows)
    ap_columns = [
        "model",
        "n",
        "preference",
        "similarity_s",
        "dense_s",
        "dense_clusters",
        "dense_converged",
        "dense_ari",
        "leveraged_s",
        "leveraged_clusters",
        "leveraged_ari",
        "leveraged_vs_dense",
    ]
    kmedoids_columns = [
        "model",
        "n",
        "kmedoids_50_s",
        "kmedoids_50_inertia",
        "kmedoids_50_ari",
        "kmedoids_rule_runs",
        "kmedoids_rule_s",
        "kmedoids_rule_inertia",
        "kmedoids_rule_ari",
    ]
    other_columns = ["model", "n", "hac_single_s", "hac_complete_s", "hac_average_s", "spectral_s"]
    command = (
        f"`python benchmarks/size_rules.py --copies {' '.join(map(str, args.copies))} --models "
        f"{' '.join(args.models)}"
        + (f" --skip-dense {' '.join(args.skip_dense)}" if args.skip_dense else "")
        + "` (one run, one thing after the other, this project's 2-core machine). The rules are "
        "in the script's docstring, stated before the run."
    )
    write_results(
        args.results,
        "Size rules: dense or leveraged AP, K-medoids' restarts, the baselines' cost",
        [command, "", "## Dense or leveraged AP at the size-scaled preference"],
        [table.reindex(columns=ap_columns).round(4).to_markdown(index=False)],
        [
            "## K-medoids: 50 restarts or the size rule's",
            "",
            table.reindex(columns=kmedoids_columns).round(4).to_markdown(index=False),
            "",
            "## The other distance baselines (seconds)",
            "",
            table.reindex(columns=other_columns).round(2).to_markdown(index=False),
        ],
    )
    return 0


def guard_main(args) -> int:
    rows = []
    for model, S, _, truth, _ in similarities(args.copies, args.models):
        row = measure_guard(model, S, truth)
        print(row, flush=True)
        rows.append(row)
    command = (
        f"`python benchmarks/size_rules.py --guard-only --copies "
        f"{' '.join(map(str, args.copies))} --models {' '.join(args.models)}` (one run, one "
        "thing after the other, this project's 2-core machine). Rule 3 is in the script's "
        "docstring, stated before the run."
    )
    return write_table(
        args.results, "Size rules: dense AP with the degenerate-state guard", command, rows
    )


def ramp_main(args) -> int:
    skip = {tuple(item.split(":")) for item in args.skip_dense}
    rows = []
    for model, S, segments, truth, _ in similarities(args.copies, args.models):
        row = measure_ramp(model, S, segments, truth, (model, str(len(S))) not in skip)
        print(row, flush=True)
        rows.append(row)
    command = (
        f"`python benchmarks/size_rules.py --ramp-only --copies "
        f"{' '.join(map(str, args.copies))} --models {' '.join(args.models)}"
        + (f" --skip-dense {' '.join(args.skip_dense)}" if args.skip_dense else "")
        + "` (one run, one thing after the other, this project's 2-core machine). Rule 4 is in "
        "the script's docstring, stated before the run. `rule_*`: with the rule; `now_*`: "
        "ap_<model> before it (unguarded dense AP); seconds include leveraged AP where the "
        "dense run fails."
    )
    title = "Size rules: a guarded dense AP restarts with a ramped preference"
    return write_table(args.results, title, command, rows)


def write_table(results: Path, title: str, command: str, rows: list[dict]) -> int:
    """The rows as one table under ``title`` and ``command``, in ``results``; returns 0."""
    write_results(results, title, [command], [pd.DataFrame(rows).round(4).to_markdown(index=False)])
    return 0


if __name__ == "__main__":
    sys.exit(main())

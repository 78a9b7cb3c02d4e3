"""Benchmark: the preference sweep with warm starts (issue 50: the sweeps are the largest kind of
step in `make run`, 105 of NATOPS' 299 s of step time).

A sweep runs AP at 80 log-spaced preferences, each from zero messages; a run takes 384
iterations on average on NATOPS (it stops once the exemplars have stayed the same for
``convergence_iter`` iterations). ``motion.ap.sweep.SWEEP_WARM_START`` starts each point from the
final messages (R, A) of the point before it (the next lower preference), as incremental AP
starts from an earlier run's messages. A warm start is another path to a fixed point: it can
stop at another one, so the answers may differ, and the rule asks how much.

The rule, stated before this ran: adopt ``SWEEP_WARM_START = True`` if on every shared data set
(the seven of benchmarks/label_free.py) and every model

1. the label-free choice (the sweep's highest silhouette, what ``preference: silhouette``
   takes) has the same number of clusters, and its partition agrees with the cold sweep's
   choice with an ARI of at least 0.95 (it may sit at a neighbouring grid point);
2. the levels (motion.ap.label_free.levels: the stable numbers of clusters the consensus and
   the reports read) give the same numbers of clusters, in the same order;
3. and the seven sets' sweeps together take at least 30 % less time.

Reported beside it, with no threshold: the grid points whose number of clusters differs, and
the points with at most n/2 clusters whose labels differ.

    NUMBA_NUM_THREADS=1 .venv/bin/python benchmarks/sweep_warm_start.py [--datasets natops]

One numba thread, as each data set's process has in `make run` (two at once on 2 cores).

Writes benchmarks/results/sweep_warm_start.md.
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
from motion.ap.label_free import levels  # noqa: E402
from motion.ap.sweep_memory import SWEEP_MEMORY  # noqa: E402
from motion.data.metrics import scores  # noqa: E402
from motion.settings import SWEEP_POINTS, APSettings  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results" / "sweep_warm_start.md"
GAIN_NEEDED = 0.30
CHOICE_AGREEMENT = 0.95  # ARI between the two sweeps' chosen partitions


def timed_sweep(S: np.ndarray, truth, warm: bool):
    """The sweep of S with ``SWEEP_WARM_START = warm``, computed afresh, and its seconds."""
    SWEEP_MEMORY.clear()
    sweeps.SWEEP_WARM_START = warm
    start = time.perf_counter()
    result = sweeps.sweep_preferences(S, SWEEP_POINTS, truth, **APSettings().options())
    return result, time.perf_counter() - start


def _chosen_labels(sweep):
    """The labels of the sweep's label-free choice (None without one)."""
    if sweep.silhouette is None:
        return None
    row = int(
        np.flatnonzero(sweep.table["preference"].to_numpy() == sweep.silhouette.preference)[0]
    )
    return sweep.labels[row]


def _level_counts(sweep) -> list[int]:
    """The numbers of clusters of the sweep's levels, widest first."""
    found = levels(sweep)
    return [] if found.empty else found["n_clusters"].tolist()


def compare(cold, warm, n: int, truth) -> dict:
    """What differs between the cold and the warm sweep of one S (the rule above)."""
    k_cold = cold.table["n_clusters"].to_numpy()
    k_warm = warm.table["n_clusters"].to_numpy()
    choosable = (k_cold <= n * sweeps.SILHOUETTE_MAX_CLUSTERS) | (
        k_warm <= n * sweeps.SILHOUETTE_MAX_CLUSTERS
    )
    labels_cold, labels_warm = _chosen_labels(cold), _chosen_labels(warm)
    if labels_cold is None or labels_warm is None:
        agreement = 1.0 if labels_cold is None and labels_warm is None else 0.0
    else:
        agreement = scores(labels_warm, labels_cold)["ari"]
    same_k = (cold.silhouette is None and warm.silhouette is None) or (
        cold.silhouette is not None
        and warm.silhouette is not None
        and cold.silhouette.n_clusters == warm.silhouette.n_clusters
    )
    levels_cold, levels_warm = _level_counts(cold), _level_counts(warm)
    ari = {}
    for name, labels in (("cold", labels_cold), ("warm", labels_warm)):
        ari[name] = np.nan if labels is None or truth is None else scores(labels, truth)["ari"]
    return {
        "choice K cold": None if cold.silhouette is None else cold.silhouette.n_clusters,
        "choice K warm": None if warm.silhouette is None else warm.silhouette.n_clusters,
        "choice agreement": agreement,
        "choice ARI cold": ari["cold"],
        "choice ARI warm": ari["warm"],
        "same choice": bool(same_k and agreement >= CHOICE_AGREEMENT),
        "levels cold": " ".join(map(str, levels_cold)),
        "levels warm": " ".join(map(str, levels_warm)),
        "same levels": levels_cold == levels_warm,
        "points K differs": int(np.sum(k_cold != k_warm)),
        "choosable labels differ": int(
            sum(
                not np.array_equal(cold.labels[i], warm.labels[i])
                for i in np.flatnonzero(choosable)
            )
        ),
        "iterations cold": int(cold.table["iterations"].sum()),
        "iterations warm": int(warm.table["iterations"].sum()),
    }


def main() -> None:
    args = parsed(shared_sets_parser(__doc__.splitlines()[0]))
    rows = []
    for name, truth, model, S in branch_similarities(args.datasets.split(","), args.cache):
        cold, seconds_cold = timed_sweep(S, truth, False)
        warm, seconds_warm = timed_sweep(S, truth, True)
        row = {"data set": name, "model": model, "n": len(S)}
        row.update({"cold s": seconds_cold, "warm s": seconds_warm})
        row.update(compare(cold, warm, len(S), truth))
        rows.append(row)
        print(row, flush=True)
    sweeps.SWEEP_WARM_START = False
    write(rows)


def write(rows: list[dict]) -> None:
    import pandas as pd

    frame = pd.DataFrame(rows)
    cold, warm = frame["cold s"].sum(), frame["warm s"].sum()
    gain = 1 - warm / cold
    same = frame[["same choice", "same levels"]]
    all_same = bool(same.to_numpy().all())
    adopted = all_same and gain >= GAIN_NEEDED
    by_set = frame.groupby("data set", sort=False)[["cold s", "warm s"]].sum()
    differing = frame[~same.all(axis=1)]
    notes = [
        "`NUMBA_NUM_THREADS=1 python benchmarks/sweep_warm_start.py` (one thread, one run, this "
        "project's 2-core machine, one sweep after the other, each computed afresh). The rule "
        "is in the script's docstring, stated before the run.",
        "",
        f"**Sweeps' time, {frame['data set'].nunique()} sets: {cold:.1f} s cold, {warm:.1f} s "
        f"warm ({gain:.0%} less; the rule needs {GAIN_NEEDED:.0%}). The same label-free choice "
        f"(K, ARI >= {CHOICE_AGREEMENT} between the two) and levels on every set and model: "
        f"{'yes' if all_same else 'NO'}. Adopted: {'yes' if adopted else 'no'}.**",
        "",
        "Where not the same: "
        + (
            "; ".join(
                f"{r['data set']} {r['model']} (choice K {r['choice K cold']} -> "
                f"{r['choice K warm']}, agreement {r['choice agreement']:.2f}; levels "
                f"[{r['levels cold']}] -> [{r['levels warm']}])"
                for _, r in differing.iterrows()
            )
            or "nowhere"
        )
        + ".",
        "",
        f"Data sets measured: {', '.join(frame['data set'].unique())}. The rule asks for every "
        "one of the seven; where it already fails on those measured, a run of the others "
        "cannot adopt it (a whole run: `--datasets` left out).",
        "",
        "Per data set (s, cold -> warm): "
        + "; ".join(
            f"{name} {r['cold s']:.1f} -> {r['warm s']:.1f}" for name, r in by_set.iterrows()
        )
        + ".",
        "",
        "`points K differs`: grid points (of 80) whose number of clusters differs; "
        "`choosable labels differ`: points with at most n/2 clusters in either sweep whose "
        "labels differ; `choice ARI`: the chosen partition against the true labels.",
    ]
    table = frame.to_markdown(index=False, floatfmt=".3g").splitlines()
    title = "The preference sweep: each point warm-started from the one before"
    write_results(RESULTS, title, notes, table)


if __name__ == "__main__":
    main()

"""Experiment: two more label-free ways to choose AP's preference from the sweep, measured on the
values the last `make run` stored, against the median (the default) by the default rule.

Stated before measuring (issue 12, 2026-12-14), both built on the resampling stability the
sweep already reports (the paper's subset-then-full check as a criterion):

- ``stability``: every number of clusters K in 2 .. n/2 that the sweep found, at the middle
  grid point of its longest run; for each, the resampled ARI (AP at that preference on 10
  random 80 % subsets against the full partition); the highest wins, ties (within 0.005) go to
  the higher silhouette.
- ``silhouette, then stability``: the same among the 5 K with the highest silhouette.

The rule (docs/results.md): per data set, the mean over the models of the ARI at the chosen
preference against the median's; a default must win on more than one data set (beyond 0.005)
and lose on none; the same model by model.

    .venv/bin/python benchmarks/label_free_candidates.py [--storage .dagster/storage] [--model ID]

Writes benchmarks/results/label_free_candidates.md.
"""

from __future__ import annotations

import argparse
import pickle
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(1, str(Path(__file__).resolve().parents[1]))
from common import write_results  # noqa: E402

from motion.ap.sweep import SILHOUETTE_MAX_CLUSTERS, resampling_stability  # noqa: E402
from motion.models import MODEL_IDS  # noqa: E402
from motion.settings import APSettings  # noqa: E402
from reports.verdicts import TIE  # noqa: E402
from resources.paths import storage_dir  # noqa: E402

RESULTS = Path(__file__).parent / "results" / "label_free_candidates.md"
DATASETS = ("blocks", "lasa", "lasa_multi", "natops")
TOP_SILHOUETTES = 5


def candidates(sweep, n: int) -> list[dict]:
    """One candidate per K in 2 .. n/2 of ``sweep``: the middle grid point of its longest run
    (the sweep's stable ranges), with that point's preference, silhouette and ARI."""
    table = sweep.table.reset_index(drop=True)
    longest: dict[int, dict] = {}
    for run in sweep.ranges.to_dict("records"):
        k = int(run["n_clusters"])
        if 2 <= k <= n * SILHOUETTE_MAX_CLUSTERS and (
            k not in longest or run["n_points"] > longest[k]["n_points"]
        ):
            longest[k] = run
    found = []
    for k, run in sorted(longest.items()):
        first = int(np.searchsorted(table["preference"].to_numpy(), run["preference_low"]))
        point = table.iloc[first + (int(run["n_points"]) - 1) // 2]
        found.append(
            {
                "k": k,
                "preference": float(point["preference"]),
                "silhouette": float(point["silhouette"]),
                "ari": float(point["ari"]),
            }
        )
    return found


def most_stable(found: list[dict]) -> dict:
    top = max(c["stability"] for c in found)
    near = [c for c in found if c["stability"] >= top - 0.005]
    return max(near, key=lambda c: np.nan_to_num(c["silhouette"], nan=-9.0))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--storage", type=Path, default=storage_dir(), help="Dagster storage")
    parser.add_argument(
        "--model", action="append", choices=MODEL_IDS, help="only this model (repeatable)"
    )
    args = parser.parse_args()
    models = args.model or list(MODEL_IDS)

    def stored(asset: str, dataset: str):
        with open(args.storage / asset / dataset, "rb") as handle:
            return pickle.load(handle)

    rows = []
    for dataset in DATASETS:
        experiments = stored("results", dataset).rows
        for model in models:
            similarity = stored(f"{model}_similarity", dataset)
            sweep = stored(f"preference_sweep_{model}", dataset)
            mine = experiments[experiments["model"] == model]
            mine = mine[mine["features"] == mine["features"].iloc[0]].set_index("algorithm")
            start = time.perf_counter()
            found = candidates(sweep, len(similarity))
            for candidate in found:
                candidate["stability"] = resampling_stability(
                    similarity.matrix, candidate["preference"], **APSettings().options()
                )
            by_silhouette = sorted(found, key=lambda c: -np.nan_to_num(c["silhouette"], nan=-9.0))[
                :TOP_SILHOUETTES
            ]
            stable, silhouette_stable = most_stable(found), most_stable(by_silhouette)
            rows.append(
                {
                    "data set": dataset,
                    "model": model,
                    "true K": int(mine["n_true_classes"].iloc[0]),
                    "median: K": int(mine.loc["ap-median", "n_clusters"]),
                    "median: ARI": float(mine.loc["ap-median", "ari"]),
                    "stability: K": stable["k"],
                    "stability: ARI": stable["ari"],
                    "resampled ARI": stable["stability"],
                    "silhouette, then stability: K": silhouette_stable["k"],
                    "silhouette, then stability: ARI": silhouette_stable["ari"],
                    "candidates": len(found),
                    "seconds": time.perf_counter() - start,
                }
            )
            print(rows[-1], flush=True)
    table = pd.DataFrame(rows)
    verdict = []
    for name in ("stability", "silhouette, then stability"):
        gain = (table[f"{name}: ARI"] - table["median: ARI"]).groupby(table["data set"]).mean()
        wins, losses = int((gain > TIE).sum()), int((gain < -TIE).sum())
        verdict.append(
            f"- **{name}**: wins {wins}, loses {losses} ("
            + ", ".join(f"{d} {gain[d]:+.3f}" for d in DATASETS if d in gain)
            + "): "
            + ("qualifies" if wins > 1 and losses == 0 else "does not qualify")
        )
        for model, mine in table.groupby("model", sort=False):
            gain = (mine[f"{name}: ARI"] - mine["median: ARI"]).set_axis(mine["data set"])
            wins, losses = int((gain > TIE).sum()), int((gain < -TIE).sum())
            verdict.append(
                f"  - {model}: wins {wins}, loses {losses}: "
                + ("qualifies" if wins > 1 and losses == 0 else "does not qualify")
            )
    write_results(
        RESULTS,
        "Label-free preference candidates built on resampling stability",
        [
            "From the stored sweeps and similarities of the last `make run` (one run of this "
            "script; AP with the default settings). ARI from the sweep's own points; the "
            "median's from the experiments.",
        ],
        table.round(3).to_markdown(index=False).splitlines(),
        footer=["", *verdict],
    )


if __name__ == "__main__":
    main()

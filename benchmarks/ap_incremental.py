"""Benchmark: incremental AP. Cluster n points, then n + m points (the n first, plus m new):
cold start from zero messages vs. warm start from the first run's messages (new entries 0).

    .venv/bin/python benchmarks/ap_incremental.py

Writes benchmarks/results/ap_incremental.md.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from sklearn.metrics import adjusted_rand_score

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import blobs, timed, write_results  # noqa: E402

from motion.ap.engine import affinity_propagation  # noqa: E402
from motion.ap.incremental import extend_messages
from motion.similarity.matrices import negative_euclidean  # noqa: E402

RESULTS = Path(__file__).parent / "results" / "ap_incremental.md"
CASES = [(1000, 50), (1000, 200), (2000, 100), (2000, 500)]


def main() -> None:
    argparse.ArgumentParser(description=__doc__.splitlines()[0]).parse_args()
    rows = [
        "| first n | new m | iterations first run | cold iterations | warm iterations "
        "| saved | cold s | warm s | same partition (ARI) |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|---|",
    ]
    affinity_propagation(np.zeros((3, 3)) - 1, max_iter=2, convergence_iter=1)  # compile
    for n, m in CASES:
        points, _ = blobs(n + m, seed=n + m)
        S = negative_euclidean(points, squared=True)
        preference = float(np.median(S[~np.eye(n + m, dtype=bool)]))
        options = {
            "preference": preference,
            "damping": 0.9,
            "max_iter": 1000,
            "convergence_iter": 50,
        }
        first = affinity_propagation(S[:n, :n], **options, return_messages=True)
        cold, cold_s = timed(lambda S=S, o=options: affinity_propagation(S, **o))
        start = extend_messages(first.messages, m)
        warm, warm_s = timed(
            lambda S=S, o=options, i=start: affinity_propagation(S, **o, init_messages=i)
        )
        ari = adjusted_rand_score(cold.labels, warm.labels)
        rows.append(
            f"| {n} | {m} | {first.n_iter} | {cold.n_iter} | {warm.n_iter} "
            f"| {1 - warm.n_iter / cold.n_iter:.0%} | {cold_s:.2f} | {warm_s:.2f} | {ari:.3f} |"
        )
        print(rows[-1], flush=True)
    write_results(
        RESULTS,
        "Incremental AP: warm start from the previous messages vs. cold start",
        [
            "Blobs in 20-D (20 centres); preference = median similarity of the full set; damping "
            "0.9, convergence_iter 50. The warm run needs at least convergence_iter iterations "
            "to confirm its exemplars."
        ],
        rows,
    )


if __name__ == "__main__":
    main()

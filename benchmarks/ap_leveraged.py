"""Benchmark: leveraged AP (motion.ap.leveraged) against dense AP at the same preference, and
alone at n = 100,000.

Blobs in 20-D (n / 500 centres, as benchmarks/ap_sparse.py), s = -||x - y||^2, and two
preferences: ``median``, the median similarity (Frey & Dueck's default; leveraged AP estimates
it from 200,000 random pairs, dense AP is given the exact one), and ``knn``, ap_sparse.py's 10 x
the median similarity of the 30 nearest neighbours (many small clusters: the hard case for a
sample of candidates, and the one where sparse AP found 240 clusters where dense AP finds 123).
At the dense sizes the table gives the agreement (ARI) of the two partitions and their net
similarities; every size gives wall time and the process's peak resident memory when the
leveraged run ends (each size in its own process, before any dense run).

    .venv/bin/python benchmarks/ap_leveraged.py [--dense-sizes 10000] [--sizes 100000]
        [--candidates 1000] [--rounds 5] [--near-shares 0.9 0.0] [--preferences median knn]

Writes benchmarks/results/ap_leveraged.md.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(1, str(Path(__file__).resolve().parents[1]))
from common import blobs, write_results  # noqa: E402

RESULTS = Path(__file__).parent / "results" / "ap_leveraged.md"


def measure(
    n: int, dense: bool, candidates: int, rounds: int, kind: str, shares: list[float]
) -> list[dict]:
    """One size and preference, in this process: leveraged AP with each share of neighbourhood
    candidates, then (when asked) dense AP on the same points, at damping 0.9 (the reference)
    and 0.8 (how much dense AP's own answer moves with its damping)."""
    from sklearn.metrics import adjusted_rand_score
    from sklearn.neighbors import NearestNeighbors

    from motion.ap.engine import affinity_propagation
    from motion.ap.leveraged import leveraged_affinity_propagation
    from motion.similarity.matrices import negative_euclidean

    points, truth = blobs(n, n_centres=max(20, n // 500), seed=n)
    # compile the kernels outside the measurement
    leveraged_affinity_propagation(points[:300], n_candidates=50, n_rounds=1, max_iter=5)
    preference = "median"
    if kind == "knn":
        distances, _ = NearestNeighbors(n_neighbors=31).fit(points).kneighbors(points)
        preference = 10.0 * float(np.median(-(distances[:, 1:] ** 2)))
    rows, partitions = [], []
    for share in shares:
        start = time.perf_counter()
        ours, summary = leveraged_affinity_propagation(
            points, preference, n_candidates=candidates, n_rounds=rounds, near_share=share
        )
        partitions.append(ours.labels)
        rows.append(
            {
                "preference": kind,
                "n": n,
                "candidates": candidates,
                "near_share": share,
                "rounds": len(summary),
                "leveraged_s": time.perf_counter() - start,
                "leveraged_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
                "iterations": [r.n_iter for r in summary],
                "converged": all(r.converged for r in summary),
                "clusters": ours.n_clusters,
                "net": ours.net_similarity,
                "ari_truth": adjusted_rand_score(truth, ours.labels),
            }
        )
    if dense:
        S = negative_euclidean(points, squared=True)
        if kind == "median":
            preference = float(np.median(S[~np.eye(n, dtype=bool)]))
        start = time.perf_counter()
        reference = affinity_propagation(S, preference=preference)
        seconds = time.perf_counter() - start
        other = affinity_propagation(S, preference=preference, damping=0.8)
        for row, labels in zip(rows, partitions, strict=True):
            row.update(
                dense_s=seconds,
                dense_clusters=reference.n_clusters,
                dense_converged=reference.converged,
                dense_net=reference.net_similarity,
                ari_dense=adjusted_rand_score(reference.labels, labels),
                dense_ari_truth=adjusted_rand_score(truth, reference.labels),
                dense_self=adjusted_rand_score(reference.labels, other.labels),
            )
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dense-sizes", type=int, nargs="*", default=[10_000])
    parser.add_argument("--sizes", type=int, nargs="*", default=[100_000])
    parser.add_argument("--candidates", type=int, default=1000)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--near-shares", type=float, nargs="+", default=[0.9, 0.0])
    parser.add_argument("--preferences", nargs="+", default=["median", "knn"])
    parser.add_argument("--one", help=argparse.SUPPRESS)  # internal: "n,dense,preference"
    args = parser.parse_args()
    if args.one:
        n, dense, kind = args.one.split(",")
        rows = measure(int(n), dense == "1", args.candidates, args.rounds, kind, args.near_shares)
        print(json.dumps(rows))
        return
    rows = []
    cases = [(n, True, kind) for kind in args.preferences for n in args.dense_sizes]
    cases += [(n, False, "median") for n in args.sizes]  # knn at 100,000: see the note below
    for n, dense, kind in cases:
        command = [sys.executable, __file__, "--one", f"{n},{int(dense)},{kind}"]
        command += ["--candidates", str(args.candidates), "--rounds", str(args.rounds)]
        # at the sizes without dense AP, only the first share (the default)
        shares = args.near_shares if dense else args.near_shares[:1]
        command += ["--near-shares", *map(str, shares)]
        done = subprocess.run(command, capture_output=True, text=True, check=True)
        rows += json.loads(done.stdout.strip().splitlines()[-1])
        print(rows[-1], flush=True)
    table = [
        "| preference | n | candidates | near share | rounds | leveraged s | leveraged peak MiB "
        "| iterations per round | converged | clusters | ARI vs truth | dense s "
        "| dense clusters | dense ARI vs truth | **ARI leveraged vs dense** "
        "| ARI dense (damping 0.8) vs dense | net similarity leveraged / dense |",
        "|---|---:|---:|---:|---:|---:|---:|---|---|---:|---:|---:|---:|---:|---:|---:|---|",
    ]
    for r in rows:
        dense = (
            f"{r['dense_s']:.1f} | {r['dense_clusters']} | {r['dense_ari_truth']:.3f} | "
            f"**{r['ari_dense']:.3f}** | {r['dense_self']:.3f} | "
            f"{r['net']:.7g} / {r['dense_net']:.7g}"
            if "dense_s" in r
            else " | | | | | "
        )
        table.append(
            f"| {r['preference']} | {r['n']} | {r['candidates']} | {r['near_share']} | "
            f"{r['rounds']} | {r['leveraged_s']:.1f} | "
            f"{r['leveraged_mib']:.0f} | {', '.join(map(str, r['iterations']))} | "
            f"{r['converged']} | {r['clusters']} | {r['ari_truth']:.3f} | {dense} |"
        )
    write_results(
        RESULTS,
        "Leveraged AP vs. dense AP",
        [
            "Blobs in 20-D (n / 500 centres), s = -squared distance, preference = the median "
            "similarity (median) or 10 x the median similarity of the 30 nearest neighbours "
            "(knn), damping 0.9, max_iter 1000, convergence_iter 100 (the pipeline's AP "
            "defaults), float32 messages for leveraged AP, float64 for dense; one run on a "
            "2-core machine, each size in its own process. Near share: the share of each "
            "round's fresh candidates taken from the nearest neighbours of the last round's "
            "exemplars (0.9, the default; 0.0 = apclusterL's all-random candidates). Peak MiB: "
            "the process's maximum resident size after the leveraged runs (Python, numpy and "
            "the points included). ARI dense (damping 0.8) vs dense: dense AP's own answer at "
            "another damping, for scale."
        ],
        table,
    )


if __name__ == "__main__":
    main()

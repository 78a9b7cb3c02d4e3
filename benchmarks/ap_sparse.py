"""Benchmark: sparse AP on k-nearest-neighbour graphs, n = 10,000 to 100,000.

Blobs in 20-D; the graph holds the k nearest neighbours of every point (symmetrised: an edge
when either point is among the other's neighbours), similarity = negative squared distance,
preference = the median edge similarity times ``--preference-scale``. Reports graph
construction and AP wall time, peak memory (tracemalloc, and the process's maximum resident
size), iterations, clusters and, at n = 10,000, the agreement (ARI) with the dense engine on the
complete similarity matrix of the same points and the same preference.

    .venv/bin/python benchmarks/ap_sparse.py [--sizes 10000 50000 100000] [--k 30]

Writes benchmarks/results/ap_sparse.md.
"""

from __future__ import annotations

import argparse
import resource
import sys
from functools import partial
from pathlib import Path

import numpy as np
from scipy import sparse
from sklearn.metrics import adjusted_rand_score
from sklearn.neighbors import NearestNeighbors

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import blobs, timed, timed_with_peak, write_results  # noqa: E402
from sparse_ap import sparse_affinity_propagation  # noqa: E402

from motion.ap.engine import affinity_propagation  # noqa: E402
from motion.similarity.matrices import negative_euclidean  # noqa: E402

RESULTS = Path(__file__).parent / "results" / "ap_sparse.md"
DAMPING, MAX_ITER, CONVERGENCE_ITER = 0.9, 1000, 50


def knn_graph(points: np.ndarray, k: int) -> sparse.csr_matrix:
    distances, neighbours = NearestNeighbors(n_neighbors=k + 1).fit(points).kneighbors(points)
    n = len(points)
    rows = np.repeat(np.arange(n), k + 1)
    graph = sparse.csr_matrix((-(distances.ravel() ** 2), (rows, neighbours.ravel())), shape=(n, n))
    return graph.minimum(graph.T).tocsr()  # both negative: the union of the two edge sets


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--sizes", type=int, nargs="+", default=[10_000, 50_000, 100_000])
    parser.add_argument("--k", type=int, default=30)
    parser.add_argument("--preference-scale", type=float, default=10.0)
    args = parser.parse_args()
    rows = [
        "| n | k | edges | graph s | adaptive damping | AP s | iterations | converged "
        "| final damping | clusters | AP peak MiB (traced) | process max RSS MiB |",
        "|---:|---:|---:|---:|---|---:|---:|---|---:|---:|---:|---:|",
    ]
    # compile the kernels outside the measurement
    warm = knn_graph(blobs(200)[0], 10)
    sparse_affinity_propagation(warm, max_iter=3, convergence_iter=1)
    dense_check = []  # (n, points, options, sparse labels): run after all sparse sizes
    for n in args.sizes:
        points, _ = blobs(n, n_centres=max(20, n // 500), seed=n)
        graph, graph_s = timed(partial(knn_graph, points, args.k))
        off = graph.data[graph.data < 0]
        preference = args.preference_scale * float(np.median(off))
        for adaptive in (False, True):
            options = dict(
                preference=preference,
                damping=DAMPING,
                max_iter=MAX_ITER,
                convergence_iter=CONVERGENCE_ITER,
                adaptive_damping=adaptive,
            )
            result, ap_s, ap_mb = timed_with_peak(
                partial(sparse_affinity_propagation, graph, **options)
            )
            # the dense check runs last, so this is the sparse runs' own peak
            rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
            rows.append(
                f"| {n} | {args.k} | {graph.nnz} | {graph_s:.1f} | {adaptive} "
                f"| {ap_s:.1f} | {result.n_iter} | {result.converged} "
                f"| {result.damping:.2f} | {result.n_clusters} | {ap_mb:.0f} | {rss:.0f} |"
            )
            print(rows[-1], flush=True)
            if n <= 10_000:
                dense_check.append((n, points, options, result))
    footer = [
        "## Sparse vs. dense on the same points and preference",
        "",
        "| n | adaptive damping | sparse clusters | dense clusters | dense converged "
        "| dense s | ARI sparse vs. dense |",
        "|---:|---|---:|---:|---|---:|---:|",
    ]
    for n, points, options, result in dense_check:
        S = negative_euclidean(points, squared=True)
        dense, seconds = timed(partial(affinity_propagation, S, **options))
        footer.append(
            f"| {n} | {options['adaptive_damping']} | {result.n_clusters} | {dense.n_clusters} "
            f"| {dense.converged} | {seconds:.1f} "
            f"| {adjusted_rand_score(dense.labels, result.labels):.3f} |"
        )
        print(footer[-1], flush=True)
        del S, dense
    write_results(
        RESULTS,
        "Sparse AP on k-nearest-neighbour graphs",
        [
            f"damping {DAMPING}, max_iter {MAX_ITER}, convergence_iter {CONVERGENCE_ITER}; "
            f"preference = {args.preference_scale} x the median edge similarity; blobs in 20-D "
            "(n / 500 centres). One run on a 2-core machine. A point can only choose an exemplar "
            "among its neighbours, so sparse AP finds more, smaller clusters than dense AP at "
            "the same preference; the ARI column shows how far the two partitions agree."
        ],
        rows,
        footer,
    )


if __name__ == "__main__":
    main()

"""Benchmark: the dense AP engine vs. scikit-learn's AffinityPropagation(affinity="precomputed").

Same similarity matrix (negative squared Euclidean distance), preference (its median, passed
to both), damping, max_iter and convergence_iter, in one process run. Reports total and
per-iteration wall time, peak traced memory (tracemalloc; the input S is allocated before and
not counted), iterations, and the agreement (ARI) of the two partitions. The "limit" is five
and a half passes over one n x n float64 array, measured in the same run (an engine that
reads and writes its arrays that often per iteration); "of limit" = limit / our time per
iteration (1.0 would be at the limit). A second table runs our engine in float32 (messages
and S in float32, half the bytes, so its limit is the same passes over a float32 array) and
gives its agreement with our float64 partition.

    .venv/bin/python benchmarks/ap_dense.py [--sizes 500 1000 2000 4000]

Writes benchmarks/results/ap_dense.md.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

import numba
import numpy as np
from sklearn.cluster import AffinityPropagation
from sklearn.metrics import adjusted_rand_score

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import blobs, timed, timed_with_peak, write_results  # noqa: E402

from motion.ap.engine import affinity_propagation  # noqa: E402
from motion.similarity.matrices import negative_euclidean  # noqa: E402

RESULTS = Path(__file__).parent / "results" / "ap_dense.md"
DAMPING, MAX_ITER, CONVERGENCE_ITER = 0.9, 400, 30


def dmp_like_features(n: int) -> np.ndarray:
    """DMP weight vectors (n, 20) of simulated block moves (motion.data.blocks, many seeds)."""
    from motion.data.blocks import generate
    from motion.data.capture import Dataset
    from motion.data.segmentation import SegmentationSettings, segment_dataset
    from motion.models.dmp.primitive import feature_matrix, fit_dmp

    features, seed = [], 100
    while sum(len(f) for f in features) < n:
        recordings, labels = generate(seed)
        dataset = Dataset("b", Path("."), tuple(recordings), tuple(labels), fps=30.0)
        segments = segment_dataset(dataset, SegmentationSettings(0.01, 5, 10, 3))
        features.append(feature_matrix([fit_dmp(s.times, s.values) for s in segments]))
        seed += 1
    return np.concatenate(features)[:n]


def pass_seconds(n: int, dtype=np.float64) -> float:
    """Seconds for one read-modify-write pass over an n x n array of ``dtype`` (best of 5)."""
    array = np.ones((n, n), dtype)
    best = np.inf
    for _ in range(5):
        _, seconds = timed(lambda: np.multiply(array, 0.5, out=array))
        best = min(best, seconds)
    return best


def run(name: str, features: np.ndarray, rows: list[str], rows_32: list[str]) -> None:
    n = len(features)
    S = negative_euclidean(features, squared=True)
    preference = float(np.median(S[~np.eye(n, dtype=bool)]))
    # warm-up outside the measurement: compile the kernels (both dtypes), start the threads
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for dtype in (np.float64, np.float32):
            affinity_propagation(
                S[:50, :50],
                preference=preference,
                max_iter=2,
                convergence_iter=1,
                dtype=dtype,
                threads=numba.config.NUMBA_NUM_THREADS,
            )
    options = {
        "preference": preference,
        "damping": DAMPING,
        "max_iter": MAX_ITER,
        "convergence_iter": CONVERGENCE_ITER,
    }
    ours, ours_s, ours_mb = timed_with_peak(lambda: affinity_propagation(S, **options))
    model = AffinityPropagation(
        affinity="precomputed",
        preference=preference,
        damping=DAMPING,
        max_iter=MAX_ITER,
        convergence_iter=CONVERGENCE_ITER,
        random_state=0,
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        _, theirs_s, theirs_mb = timed_with_peak(lambda: model.fit(S))
    ours_iter = ours_s / ours.n_iter
    theirs_iter = theirs_s / model.n_iter_
    limit = 5.5 * pass_seconds(n)
    both = ours.converged and model.n_iter_ < MAX_ITER
    ari = adjusted_rand_score(model.labels_, ours.labels)
    rows.append(
        f"| {name} | {n} | {ours.n_iter} / {model.n_iter_} | {ours_s:.2f} / {theirs_s:.2f} "
        f"| {1e3 * ours_iter:.1f} / {1e3 * theirs_iter:.1f} | {theirs_iter / ours_iter:.1f}x "
        f"| {ours_mb:.0f} / {theirs_mb:.0f} | {ours_mb / theirs_mb:.2f} "
        f"| {1e3 * limit:.1f} | {limit / ours_iter:.2f} "
        f"| {ari:.3f}{'' if both else ' (not both converged)'} | {ours.n_clusters} |"
    )
    print(rows[-1], flush=True)

    S_32 = S.astype(np.float32)
    ours_32, ours_32_s = timed(lambda: affinity_propagation(S_32, **options, dtype=np.float32))
    iter_32 = ours_32_s / ours_32.n_iter
    limit_32 = 5.5 * pass_seconds(n, np.float32)
    rows_32.append(
        f"| {name} | {n} | {ours_32.n_iter} | {ours_32_s:.2f} | {1e3 * iter_32:.1f} "
        f"| {ours_iter / iter_32:.2f}x | {theirs_iter / iter_32:.1f}x | {1e3 * limit_32:.1f} "
        f"| {limit_32 / iter_32:.2f} | {adjusted_rand_score(ours.labels, ours_32.labels):.3f} "
        f"| {ours_32.n_clusters} |"
    )
    print(rows_32[-1], flush=True)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--sizes", type=int, nargs="+", default=[500, 1000, 2000, 4000])
    args = parser.parse_args()
    rows = [
        "| data | n | iterations ours / sklearn | total s ours / sklearn "
        "| ms per iteration ours / sklearn | speed-up per iteration "
        "| peak MiB ours / sklearn | memory ratio | limit ms | of limit | ARI | clusters |",
        "|---|---:|---|---|---|---:|---|---:|---:|---:|---|---:|",
    ]
    rows_32 = [
        "",
        "Ours in float32 (same data, preference and options):",
        "",
        "| data | n | iterations | total s | ms per iteration | speed-up vs our float64 "
        "| speed-up vs sklearn (float64) | limit ms (float32) | of limit | ARI vs our float64 "
        "| clusters |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    features = dmp_like_features(max(args.sizes))
    for n in args.sizes:
        points, _ = blobs(n)
        run("blobs 20-D", points, rows, rows_32)
        run("DMP weights (blocks moves)", features[:n], rows, rows_32)
    write_results(
        RESULTS,
        "Dense AP: motion.ap.engine vs. scikit-learn",
        [
            f"damping {DAMPING}, max_iter {MAX_ITER}, convergence_iter {CONVERGENCE_ITER}, "
            "preference = median similarity for both; float64; 2 cores, one run: compare "
            "within a row."
        ],
        rows + rows_32,
    )


if __name__ == "__main__":
    main()

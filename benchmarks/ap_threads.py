"""Benchmark: AP's numba threads at the sizes the pipeline meets, alone and two copies at once.

The executor runs two steps at once on a 2-core machine, so two AP runs (or an AP run and an
HMM fit) often share the cores. For n = 24 ... 1000 this measures the dense engine's time per
iteration with 1 thread, with every thread numba has, with the engine's own choice
(:func:`motion.ap.engine.ap_threads`), and scikit-learn's, each measured alone and as two
copies running at the same time in two processes (the median of the two). Fixed 200
iterations (convergence off), the median similarity as preference, float64.

    .venv/bin/python benchmarks/ap_threads.py [--sizes 24 50 100 200 360 500 1000]

Writes benchmarks/results/ap_threads.md.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
import warnings
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import blobs, write_results  # noqa: E402

RESULTS = Path(__file__).parent / "results" / "ap_threads.md"
ITERATIONS = 200
ENGINES = ("1 thread", "all threads", "engine's choice", "scikit-learn")


def per_iteration_ms(n: int, engine: str, repeats: int = 3) -> float:
    """Best-of-``repeats`` milliseconds per iteration of ``engine`` on blobs of n points."""
    import numba
    from sklearn.cluster import AffinityPropagation

    from motion.ap.engine import affinity_propagation
    from motion.similarity.matrices import negative_euclidean

    points, _ = blobs(n)
    S = negative_euclidean(points, squared=True)
    preference = float(np.median(S[~np.eye(n, dtype=bool)]))
    options = {"preference": preference, "max_iter": ITERATIONS, "convergence_iter": ITERATIONS}
    threads = {"1 thread": 1, "all threads": numba.config.NUMBA_NUM_THREADS}.get(engine)
    affinity_propagation(S, **{**options, "max_iter": 3, "threads": threads})  # compile, warm
    best = np.inf
    for _ in range(repeats):
        start = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            if engine == "scikit-learn":
                model = AffinityPropagation(
                    affinity="precomputed",
                    preference=preference,
                    max_iter=ITERATIONS,
                    convergence_iter=ITERATIONS,
                    random_state=0,
                ).fit(S)
                n_iter = model.n_iter_
            else:
                n_iter = affinity_propagation(S, **options, threads=threads).n_iter
        best = min(best, (time.perf_counter() - start) / max(n_iter, 1))
    return 1e3 * best


def two_at_once(pool: ProcessPoolExecutor, n: int, engine: str) -> float:
    """The median of two copies' times, started together in two processes."""
    futures = [pool.submit(per_iteration_ms, n, engine) for _ in range(2)]
    return statistics.median(f.result() for f in futures)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[24, 50, 100, 200, 360, 500, 1000])
    args = parser.parse_args()
    from motion.ap.engine import ap_threads

    header = " | ".join(f"{e} alone / two at once" for e in ENGINES)
    rows = [
        f"| n | engine's threads | {header} |",
        "|---:|---:|" + "---|" * len(ENGINES),
    ]
    with ProcessPoolExecutor(max_workers=2) as pool:
        for n in args.sizes:
            cells = []
            for engine in ENGINES:
                alone = pool.submit(per_iteration_ms, n, engine).result()
                cells.append(f"{alone:.3f} / {two_at_once(pool, n, engine):.3f}")
            rows.append(f"| {n} | {ap_threads(n)} | " + " | ".join(cells) + " |")
            print(rows[-1], flush=True)
    write_results(
        RESULTS,
        "AP threads: ms per iteration, alone and two copies at once",
        [
            f"{ITERATIONS} iterations (no early stop), blobs 20-D, median preference, float64; "
            "best of 3 per copy; 'two at once' = median of two processes started together; "
            "2 cores, one run: compare within a row. 'engine's choice' is what the pipeline "
            "runs alone (motion.ap.engine.ap_threads: one thread below "
            "motion.ap.engine.THREADS_MIN_N points, else every thread numba was given); two "
            "concurrent steps of the pipeline's executor get NUMBA_NUM_THREADS = cores // 2 = 1 "
            "each (pipelines/executors.py), i.e. the '1 thread' column's 'two at once'."
        ],
        rows,
    )


if __name__ == "__main__":
    main()

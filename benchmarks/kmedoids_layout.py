"""Benchmark: K-medoids' restarts on a row-major against a column-major distance matrix.

The K-medoids baseline is the best of 50 PAM runs (k-medoids++ starts, FastPAM1's swaps, the
``kmedoids`` package). FastPAM1's inner loop runs down a column of the matrix; the pipeline's
distances are row-major (C order), so each step of that loop jumps a whole row. The same
values in column-major order (Fortran; :func:`motion.baselines.clusterers.pam_matrix`) give the same
swaps with the memory read in order.

On the blocks scale data set (``python -m motion.data.blocks OUT --copies N``) at each size: the
rocket model's distances (the headline model; AP's cluster count there is 4), then
``--restarts`` PAM runs from the same k-medoids++ starts on either layout: seconds per
restart, and whether every run ended on the same medoids with the same objective.

    .venv/bin/python benchmarks/kmedoids_layout.py [--copies 100 417] [--restarts 5]

Writes benchmarks/results/kmedoids_layout.md.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(1, str(Path(__file__).resolve().parents[1]))
from common import write_results  # noqa: E402

from motion.baselines.clusterers import pam_matrix  # noqa: E402
from motion.data.blocks import write_blocks  # noqa: E402
from motion.data.segmentation import SegmentationSettings, segment_dataset  # noqa: E402
from motion.models import MODEL_BY_ID, fit_and_compare  # noqa: E402
from motion.models.datasets import load_dataset  # noqa: E402

RESULTS = Path(__file__).parent / "results" / "kmedoids_layout.md"
N_CLUSTERS = 4


def rocket_distances(copies: int) -> np.ndarray:
    """The rocket model's distances (n, n), row-major, on blocks x ``copies``."""
    with tempfile.TemporaryDirectory(prefix="kmedoids-layout-") as name:
        folder = Path(name) / f"blocks_x{copies}"
        write_blocks(folder, copies=copies)
        dataset = load_dataset(folder)
        segments = segment_dataset(dataset, SegmentationSettings())
        fitted = fit_and_compare(MODEL_BY_ID["rocket"], segments, dataset.defaults, ())
    return np.ascontiguousarray(-fitted["rocket"][1].matrix)


def restarts(distances: np.ndarray, starts: list[np.ndarray]) -> tuple[float, list]:
    """(seconds per restart, each run's (medoids, objective)) of FastPAM1 from ``starts``."""
    import kmedoids as fast_kmedoids

    found = []
    begin = time.perf_counter()
    for start in starts:
        result = fast_kmedoids.fastpam1(distances, start, max_iter=300)
        medoids = np.sort(np.asarray(result.medoids))
        found.append((medoids, float(np.sum(np.min(distances[:, medoids], axis=1)))))
    return (time.perf_counter() - begin) / len(starts), found


def main(argv: list[str] | None = None) -> int:
    from sklearn_extra.cluster import KMedoids

    parser = argparse.ArgumentParser(prog="benchmarks/kmedoids_layout.py")
    parser.add_argument("--copies", type=int, nargs="+", default=[100, 417])
    parser.add_argument("--restarts", type=int, default=5)
    args = parser.parse_args(argv)
    rows = [
        "| segments | row-major s / restart | column-major s / restart | speed-up | copy s | "
        "same medoids and objective |",
        "|---:|---:|---:|---:|---:|---|",
    ]
    for copies in args.copies:
        row_major = np.maximum(rocket_distances(copies), 0.0)
        begin = time.perf_counter()
        column_major = pam_matrix(row_major)
        copy_seconds = time.perf_counter() - begin
        starts = []
        for seed in range(args.restarts):
            with warnings.catch_warnings():
                warnings.filterwarnings("ignore", category=FutureWarning)
                starts.append(
                    np.asarray(
                        KMedoids(
                            N_CLUSTERS, metric="precomputed", init="k-medoids++"
                        )._initialize_medoids(row_major, N_CLUSTERS, np.random.RandomState(seed))
                    )
                )
        row_seconds, row_found = restarts(row_major, starts)
        column_seconds, column_found = restarts(column_major, starts)
        same = all(
            np.array_equal(a[0], b[0]) and a[1] == b[1]
            for a, b in zip(row_found, column_found, strict=True)
        )
        speed_up = row_seconds / column_seconds
        row = (
            f"| {len(row_major)} | {row_seconds:.3f} | {column_seconds:.3f} | {speed_up:.2f}x | "
            f"{copy_seconds:.2f} | {'yes' if same else 'NO'} |"
        )
        print(row, flush=True)
        rows.append(row)
    write_results(
        RESULTS,
        "K-medoids: PAM's restarts on a row-major and a column-major distance matrix",
        [
            f"FastPAM1 (the `kmedoids` package) from the same {args.restarts} k-medoids++ "
            f"starts at K = {N_CLUSTERS} on the rocket model's distances of the blocks scale "
            "data set, on the row-major matrix (as the pipeline held it) and on its "
            "column-major copy (`motion.baselines.clusterers.pam_matrix`, made once per K-medoids "
            "step). "
            "One run, 2 cores, nothing else running."
        ],
        rows,
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())

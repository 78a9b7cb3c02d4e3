"""Benchmark: the full symmetrised HMM distance matrix, naive hmmlearn loop vs. batched.

Naive = what the paper's method costs with hmmlearn alone: ``model.sample`` per model, then
N^2 calls of ``model.score``. Batched = motion.models.hmm.gaussian_hmm: vectorised sampling, then
the batched log-space forward algorithm. Both are timed end to end (sampling + scoring + the matrix)
in the same process, with peak traced memory (tracemalloc), and their matrices are compared on the
same samples (the naive loop scored on the batched run's samples).

    .venv/bin/python benchmarks/hmm_distance.py [--natops DIR] [--n-synthetic 1000]

Writes benchmarks/results/hmm_distance.md.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import timed, write_results  # noqa: E402

from motion.importers.uea import import_ts
from motion.models.datasets import load_dataset
from motion.models.hmm.distance import (
    distance_matrix,
    draw_samples,
    hmm_distances_naive,
    score_samples,
)
from motion.models.hmm.gaussian_hmm import HMM, Standardiser, fit_hmm, to_hmmlearn

RESULTS = Path(__file__).parent / "results" / "hmm_distance.md"


def peak_mib(function) -> float:
    """Peak traced memory of a second, separate call (tracemalloc slows Python-heavy code
    several-fold, so it never wraps the timed call)."""
    tracemalloc.start()
    function()
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return peak / 2**20


def naive_end_to_end(models: list[HMM], lengths: list[int], seed: int) -> np.ndarray:
    learned = [to_hmmlearn(m) for m in models]
    samples = []
    for number, (model, length) in enumerate(zip(learned, lengths, strict=True)):
        model.random_state = seed + number
        samples.append(model.sample(length)[0][None])
    return hmm_distances_naive(models, samples)


def batched_end_to_end(models: list[HMM], lengths: list[int], seed: int):
    samples = draw_samples(models, lengths, n_samples=1, seed=seed)
    return distance_matrix(score_samples(models, samples), len(models)), samples


def natops_models(folder: Path) -> tuple[list[HMM], list[int], float]:
    with tempfile.TemporaryDirectory() as out:
        import_ts(sorted(folder.glob("*.ts")), Path(out) / "natops")
        dataset = load_dataset(Path(out) / "natops")
    arrays = [r.values for r in dataset.recordings]
    standardise = Standardiser.fit(arrays)
    start = time.perf_counter()
    models = [fit_hmm(standardise(a), n_states=5, seed=0) for a in arrays]
    return models, [len(a) for a in arrays], time.perf_counter() - start


def synthetic_models(n: int, n_states=5, n_channels=24, length=51, seed=0):
    rng = np.random.default_rng(seed)
    models = []
    for _ in range(n):
        transmat = rng.dirichlet(np.ones(n_states) * 0.5, size=n_states)
        models.append(
            HMM(
                startprob=rng.dirichlet(np.ones(n_states)),
                transmat=transmat,
                means=rng.normal(size=(n_states, n_channels)),
                variances=rng.uniform(0.2, 1.5, size=(n_states, n_channels)),
                iterations=0,
                converged=True,
                n_frames=length,
                log_likelihood=0.0,
                settings={},
            )
        )
    return models, [length] * n


def run_case(name: str, models, lengths, rows: list[str]) -> None:
    n = len(models)
    batched_end_to_end(models[:3], lengths[:3], 0)  # compile (or load) the kernel first
    print(f"{name}: N = {n}, batched ...", flush=True)
    (batched, samples), batched_s = timed(lambda: batched_end_to_end(models, lengths, 0))
    batched_mb = peak_mib(lambda: batched_end_to_end(models, lengths, 0))
    print(f"{name}: naive (hmmlearn sample + N^2 score) ...", flush=True)
    naive, naive_s = timed(lambda: naive_end_to_end(models, lengths, 0))
    # The naive loop holds only the N x N result beside hmmlearn's per-call temporaries: its
    # peak is measured on the first 50 models and the result matrix added.
    subset = min(n, 50)
    naive_mb = peak_mib(lambda: naive_end_to_end(models[:subset], lengths[:subset], 0))
    naive_mb += (n * n - subset * subset) * 8 / 2**20
    agreement = np.max(np.abs(hmm_distances_naive(models, samples) - batched)) if n <= 400 else None
    rows.append(
        f"| {name} | {n} | {naive_s:.1f} | {naive_mb:.1f} | {batched_s:.2f} | {batched_mb:.1f} "
        f"| {naive_s / batched_s:.0f}x | "
        + (f"{agreement:.1e}" if agreement is not None else "not checked (N > 400)")
        + " |"
    )
    print(rows[-1], flush=True)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument(
        "--natops", type=Path, default=Path(__file__).resolve().parents[2] / "shared/data/natops"
    )
    parser.add_argument("--n-synthetic", type=int, default=1000)
    args = parser.parse_args()

    rows = [
        "| data | N | naive s | naive peak MiB | batched s | batched peak MiB | speed-up "
        "| max abs difference, same samples |",
        "|---|---:|---:|---:|---:|---:|---:|---|",
    ]
    notes = []
    if args.natops.exists():
        models, lengths, fit_seconds = natops_models(args.natops)
        notes.append(
            f"NATOPS: 360 HMMs (5 states, 24 channels, 51 frames) fitted in "
            f"{fit_seconds:.1f} s (not part of the timings)."
        )
        run_case("NATOPS", models, lengths, rows)
    else:
        notes.append(f"NATOPS not found at {args.natops}: skipped.")
    if args.n_synthetic:
        models, lengths = synthetic_models(args.n_synthetic)
        run_case("synthetic (5 states, 24 channels, T = 51)", models, lengths, rows)

    write_results(
        RESULTS,
        "HMM distance matrix: naive hmmlearn loop vs. batched forward algorithm",
        [
            "One sampled sequence per model of its segment's length; times include sampling.",
            "Measured in one run on one machine (2 cores, shared): compare within a row.",
        ],
        rows,
        notes,
    )


if __name__ == "__main__":
    main()

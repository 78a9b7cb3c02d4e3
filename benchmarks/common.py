"""Shared helpers for the benchmark scripts: timing, traced peak memory, test data."""

from __future__ import annotations

import time
import tracemalloc

import numpy as np


def timed(function):
    """(value, seconds) of one call."""
    start = time.perf_counter()
    value = function()
    return value, time.perf_counter() - start


def timed_with_peak(function):
    """(value, seconds, peak MiB traced by tracemalloc) of one call; for numpy-heavy code,
    where tracing costs little (it slows Python-heavy code several-fold)."""
    tracemalloc.start()
    start = time.perf_counter()
    value = function()
    seconds = time.perf_counter() - start
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return value, seconds, peak / 2**20


def blobs(n: int, dim: int = 20, n_centres: int = 20, seed: int = 0, spread: float = 1.0):
    """n points (n, dim) around n_centres Gaussian centres, and their centre labels."""
    rng = np.random.default_rng(seed)
    centres = rng.normal(0.0, 6.0, (n_centres, dim))
    labels = rng.integers(0, n_centres, n)
    return centres[labels] + rng.normal(0.0, spread, (n, dim)), labels


def write_results(path, title: str, notes: list[str], rows: list[str], footer=()) -> str:
    """Write a benchmark's Markdown table (title, notes, the table rows, footer lines) to
    ``path`` and return the text."""
    text = "\n".join([f"# {title}", "", *notes, "", *rows, "", *footer, ""])
    path.parent.mkdir(exist_ok=True)
    path.write_text(text)
    print(text)
    return text


def pipeline_leveraged_ap(source, preference: float, seed: int | None = None):
    """Leveraged AP on a column ``source`` with the settings ``ap_<model>`` uses (first
    candidates, rounds, candidates per cluster; no memory cap), the random candidates drawn
    with ``seed`` (default: the pipeline's): (result, rounds)."""
    from motion.ap.leveraged import leveraged_ap_on
    from motion.settings import (
        LEVERAGED_CANDIDATES,
        LEVERAGED_PER_CLUSTER,
        LEVERAGED_ROUNDS,
        LEVERAGED_SEED,
    )

    return leveraged_ap_on(
        source,
        preference,
        n_candidates=LEVERAGED_CANDIDATES,
        n_rounds=LEVERAGED_ROUNDS,
        per_cluster=LEVERAGED_PER_CLUSTER,
        rng=np.random.default_rng(LEVERAGED_SEED if seed is None else seed),
    )

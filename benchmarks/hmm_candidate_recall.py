"""Benchmark: how many of each segment's true nearest neighbours by the HMM distance a cheap
proxy finds (issue 52, item 1: the HMM distances on candidate pairs need each segment's
candidates from something cheaper than the n^2 eq. (4) distances).

For the scale data set (``python -m motion.data.blocks``) at ``--segments``, or a UEA ``.ts``
file imported as a data set (``--ts``, e.g. all 10,992 PenDigits cases), the HMMs fitted by the
pipeline's asset with the data set's settings, the dense symmetrised Monte-Carlo distances
of eq. (4) before scaling (``hmm_unscaled_distances``, what ``hmm_similarity`` scales), and, per
proxy and candidate-list size c, the recall of the k true nearest: the mean over segments of
|k nearest by the HMM distance, among the c nearest by the proxy| / k, the segment itself left
out of both. k = 7 is the self-tuning neighbour (SELF_TUNING_NEIGHBOUR), k = 20 a cluster's
worth. Proxies:

- ``trajectory``: each segment's trajectory resampled to 20 frames, channels standardised over
  the data set (``trajectory_proxy``, what ``hmm_candidate_pairs`` searches its scales from);
- ``hmm means``: the HMM's state means, states ordered by their first channel, flattened and
  standardised (the HMMs' own parameters, no sampling);
- ``random``: c random segments, the floor (expected recall c / (n - 1)).

Then the pipeline's own search for each proxy (``nearest_by_distance``, what
``hmm_candidate_pairs`` finds its self-tuning scales with): the proxy's PROXY_NEIGHBOURS (30)
nearest at their exact distances, then NN-descent rounds; its recall of the k nearest among the
k it returns, and the pair distances it computed, as a share of the n(n - 1)/2 of the dense
matrix.

    .venv/bin/python benchmarks/hmm_candidate_recall.py [--segments 2400] [--ts FILE --fps 8]

Writes benchmarks/results/hmm_candidate_recall.md (``--ts``: hmm_candidate_recall_<name>.md).
The copies of the scale data set are noisy repeats of 24 recordings: each segment has about
n / 24 near-duplicates, and which of them are its 7 nearest is decided by the Monte-Carlo noise
of the distance as much as by the motion, so recall there is a floor for real data.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(1, str(Path(__file__).resolve().parents[1]))
from candidate_pairs import models_of  # noqa: E402
from common import write_results  # noqa: E402

RESULTS = Path(__file__).parent / "results" / "hmm_candidate_recall.md"
TRUE_NEIGHBOURS = (7, 20)
CANDIDATES = (10, 30, 100, 300)


def nearest_by(distances: np.ndarray, k: int) -> np.ndarray:
    """(n, k) each row's k nearest columns of ``distances`` (n, n), itself left out."""
    d = distances.astype(float, copy=True)
    np.fill_diagonal(d, np.inf)
    return np.argpartition(d, k, axis=1)[:, :k]


def proxy_candidates(proxy: np.ndarray, c: int) -> np.ndarray:
    """(n, c) each segment's c nearest by the Euclidean ``proxy`` (n, p), itself left out."""
    from sklearn.neighbors import NearestNeighbors

    found = NearestNeighbors().fit(proxy).kneighbors(proxy, c + 1)[1]
    return np.array([row[row != i][:c] for i, row in enumerate(found)])


def recall(truth: np.ndarray, candidates: np.ndarray) -> float:
    """Mean over rows of the share of ``truth``'s row (n, k) in ``candidates``' row (n, c)."""
    hits = [len(np.intersect1d(t, c)) / len(t) for t, c in zip(truth, candidates, strict=True)]
    return float(np.mean(hits))


class CountedPairs:
    """The dense ``distances`` (n, n) as :class:`motion.similarity.pair_distances.PairDistances`,
    counting the pairs asked for (the same values the HMM's pair distances compute: the same
    sampled sequences)."""

    def __init__(self, distances: np.ndarray):
        self.distances_ = distances
        self.n = len(distances)
        self.asked = 0

    def distances(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        self.asked += len(rows) * len(cols)
        return self.distances_[np.ix_(rows, cols)]

    def pairs(self, i: np.ndarray, j: np.ndarray) -> np.ndarray:
        self.asked += len(i)
        return self.distances_[i, j]


def hmm_means_proxy(models) -> np.ndarray | None:
    """(n, K x D) state means ordered by their first channel, standardised; None when the fits
    have different numbers of states (fallback fits)."""
    if len({m.n_states for m in models}) != 1:
        return None
    flat = np.stack([m.means[np.argsort(m.means[:, 0])].ravel() for m in models])
    spread = flat.std(axis=0)
    return (flat - flat.mean(axis=0)) / np.where(spread > 0, spread, 1.0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--segments", type=int, default=2400, help="a multiple of 24")
    parser.add_argument("--ts", type=Path, help="a UEA .ts file instead of the scale data set")
    parser.add_argument("--fps", type=float, default=30.0, help="frame rate of --ts")
    args = parser.parse_args()

    from motion.data.blocks import write_blocks
    from motion.importers.uea import main as import_ts
    from motion.models.hmm.record import hmm_unscaled_distances
    from motion.similarity.candidate_pairs import trajectory_proxy

    with tempfile.TemporaryDirectory() as folder:
        folder = Path(folder)
        start = time.perf_counter()
        if args.ts is None:
            name, what, results = "scale", "The scale data set", RESULTS
            write_blocks(folder / "data" / name, copies=args.segments // 24)
        else:
            name = args.ts.stem.lower()
            what, results = f"`{args.ts.name}`", RESULTS.with_name(f"{RESULTS.stem}_{name}.md")
            assert (
                import_ts([str(folder / "data" / name), str(args.ts), "--fps", str(args.fps)]) == 0
            )
        segments, fitted = models_of(folder, name, ["hmm"])
        models, compare = fitted["hmm"]
        fit_seconds = time.perf_counter() - start
        start = time.perf_counter()
        distances = hmm_unscaled_distances(models, segments, compare)
        dense_seconds = time.perf_counter() - start
    n = len(segments)
    truths = {k: nearest_by(distances, k) for k in TRUE_NEIGHBOURS}
    proxies = {"trajectory": trajectory_proxy(segments), "hmm means": hmm_means_proxy(models)}
    rng = np.random.default_rng(0)
    rows = [
        "| proxy | candidates c | seconds | "
        + " | ".join(f"recall of the {k} nearest" for k in TRUE_NEIGHBOURS)
        + " |",
        "|---|---:|---:|" + "---:|" * len(TRUE_NEIGHBOURS),
    ]
    for name, proxy in [*proxies.items(), ("random", None)]:
        if name != "random" and proxy is None:
            rows.append(f"| {name} | - | - |" + " fits with different state counts |" * 2)
            continue
        for c in [c for c in CANDIDATES if c < n - 1]:
            start = time.perf_counter()
            if proxy is None:
                candidates = np.array(
                    [rng.choice(np.delete(np.arange(n), i), c, replace=False) for i in range(n)]
                )
            else:
                candidates = proxy_candidates(proxy, c)
            seconds = time.perf_counter() - start
            found = " | ".join(f"{recall(truths[k], candidates):.3f}" for k in TRUE_NEIGHBOURS)
            rows.append(f"| {name} | {c} | {seconds:.2f} | {found} |")
            print(rows[-1], flush=True)
    from motion.similarity.candidate_pairs import nearest_by_distance

    search = [
        "| proxy | pairs computed | seconds | "
        + " | ".join(f"recall of the {k} nearest" for k in TRUE_NEIGHBOURS)
        + " |",
        "|---|---:|---:|" + "---:|" * len(TRUE_NEIGHBOURS),
    ]
    for name, proxy in proxies.items():
        if proxy is None:
            continue
        pairs = CountedPairs(distances)
        start = time.perf_counter()
        found, _ = nearest_by_distance(pairs, proxy, max(TRUE_NEIGHBOURS))
        seconds = time.perf_counter() - start
        share = pairs.asked / (n * (n - 1) / 2)
        recalls = " | ".join(f"{recall(truths[k], found[:, :k]):.3f}" for k in TRUE_NEIGHBOURS)
        search.append(f"| {name} | {pairs.asked:,} ({share:.1%}) | {seconds:.1f} | {recalls} |")
        print(search[-1], flush=True)
    rows += ["", "The pipeline's search (proxy start, then NN-descent):", "", *search]
    notes = [
        f"{what} at {n:,} segments, its HMMs fitted by `hmm_models` "
        f"({fit_seconds:.0f} s with writing or importing the data, capture and segments), "
        "the dense eq. (4) distances "
        f"({n:,}^2, {dense_seconds:.0f} s) as the truth. One run, 2 cores. See the script's "
        "docstring for the proxies.",
    ]
    title = "HMM distances: the true nearest among a proxy's candidates"
    write_results(results, title, notes, rows)


if __name__ == "__main__":
    main()

"""Benchmark: where leveraged AP on candidate pairs takes the neighbours of its exemplars.

Each round, leveraged AP takes as fresh candidates the nearest neighbours of the current
exemplars. On a dense similarity (``MatrixColumns``) they are the nearest by the exemplar's own
column of S. On candidate pairs there is no S to look in, only the columns the round just
computed. The current code takes an exemplar's neighbours from that column; the exemplars are
always among the round's candidates. The earlier code took them from the proxy (the
standardised trajectory, 20 frames).

For the scale data set (``python -m motion.data.blocks``) at ``--segments`` and each model, per
leveraged-AP seed, three runs at the same preference (the median of 20,000 random pairs, as
``ap_<model>`` takes it):

- neighbours by the proxy;
- neighbours by the known columns;
- for reference, leveraged AP on the dense S.

Each run reports its clusters, its ARI against dense AP's partition, and AP's objective (net
similarity) on the dense S relative to dense AP's.

    .venv/bin/python benchmarks/candidate_neighbours.py [--segments 2400] [--seeds 4]

Writes benchmarks/results/candidate_neighbours.md.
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
from candidate_pairs import fitted_models  # noqa: E402
from common import pipeline_leveraged_ap, write_results  # noqa: E402

from motion.similarity.candidate_pairs import CandidatePairs  # noqa: E402

RESULTS = Path(__file__).parent / "results" / "candidate_neighbours.md"


class ProxyNeighbours(CandidatePairs):
    """Candidate pairs whose exemplars' neighbours always come from the proxy (the code
    before the known columns were used)."""

    def nearest(self, centres, q):
        q = min(q, self.n - 1)
        _, found = self._neighbours().kneighbors(self.proxy[np.asarray(centres, int)], q + 1)
        for centre, row in zip(centres, found, strict=True):
            yield row[row != centre][:q]


def measure(model_id: str, models, segments, compare, seeds: int) -> list[dict]:
    from sklearn.metrics import adjusted_rand_score

    from motion.ap.assignment import net_similarity
    from motion.ap.engine import AffinityPropagationWarning, affinity_propagation
    from motion.ap.leveraged import MatrixColumns, matrix_preference
    from motion.models import MODEL_BY_ID
    from motion.similarity.candidate_pairs import pairs_preference

    model = MODEL_BY_ID[model_id]
    n = len(segments)
    rows = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AffinityPropagationWarning)
        S = model.similarity(models, segments, compare).matrix
        dense_preference = np.full(n, matrix_preference(S, "median", seed=0))
        dense = affinity_propagation(S, preference=dense_preference[0])
        dense_net = net_similarity(S, dense_preference, dense.labels, dense.exemplars)
        columns = model.candidate_pairs(models, segments, compare)
        proxy = ProxyNeighbours(
            columns.pairs_source, columns.proxy, columns.scales, columns.keep_unscaled
        )
        preference = pairs_preference(columns, "median", seed=0)
        for seed in range(seeds):
            for name, source in (
                ("proxy", proxy),
                ("known columns", columns),
                ("dense S (reference)", MatrixColumns(S)),
            ):
                if isinstance(source, CandidatePairs):
                    source.drop_cache()
                start = time.perf_counter()
                found, _ = pipeline_leveraged_ap(source, preference, seed)
                net = net_similarity(S, dense_preference, found.labels, found.exemplars)
                rows.append(
                    {
                        "model": model_id,
                        "n": n,
                        "seed": seed,
                        "neighbours": name,
                        "clusters": found.n_clusters,
                        "dense_clusters": dense.n_clusters,
                        "ari": adjusted_rand_score(dense.labels, found.labels),
                        # net similarities are negative: above 0 % is a worse objective
                        "net_gap": 100 * (net / dense_net - 1),
                        "seconds": time.perf_counter() - start,
                    }
                )
                print(rows[-1], flush=True)
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--segments", type=int, default=2400)
    parser.add_argument("--seeds", type=int, default=4)
    parser.add_argument("--models", nargs="*", default=["hmm", "dtw"])
    args = parser.parse_args()
    rows = []
    with tempfile.TemporaryDirectory(prefix="motion-candidate-neighbours-") as name:
        segments, fitted = fitted_models(args.segments, args.models, Path(name))
        for model_id, (models, compare) in fitted.items():
            rows += measure(model_id, models, segments, compare, args.seeds)
    table = [
        "| model | n | seed | neighbours | clusters (dense AP) | ARI vs dense AP "
        "| net similarity vs dense AP's | seconds |",
        "|---|---:|---:|---|---:|---:|---:|---:|",
    ]
    for r in rows:
        table.append(
            f"| {r['model']} | {r['n']:,} | {r['seed']} | {r['neighbours']} "
            f"| {r['clusters']} ({r['dense_clusters']}) | {r['ari']:.3f} "
            f"| {r['net_gap']:+.2f} % | {r['seconds']:.0f} |"
        )
    summary = [
        "| model | neighbours | mean ARI vs dense AP | mean net-similarity gap |",
        "|---|---|---:|---:|",
    ]
    for model_id in args.models:
        for name in ("proxy", "known columns", "dense S (reference)"):
            picked = [r for r in rows if r["model"] == model_id and r["neighbours"] == name]
            summary.append(
                f"| {model_id} | {name} | {np.mean([r['ari'] for r in picked]):.3f} "
                f"| {np.mean([r['net_gap'] for r in picked]):+.2f} % |"
            )
    notes = [
        f"The scale data set at {args.segments:,} segments, the data set's default settings, "
        f"leveraged AP with the pipeline's settings at the median of 20,000 random pairs, "
        f"seeds 0-{args.seeds - 1}. Net similarity on the dense S at its exact median, "
        "relative to dense AP's. A gap above 0 % is a worse objective. One run, 2 cores.",
    ]
    write_results(
        RESULTS, "Leveraged AP on candidate pairs: whose neighbours", notes, table, ["", *summary]
    )


if __name__ == "__main__":
    main()

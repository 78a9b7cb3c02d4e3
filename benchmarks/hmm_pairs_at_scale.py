"""Benchmark: the HMM branch's AP on candidate pairs against its dense AP, at the pipeline's own
preference (issue 52: the measurement a size rule for the HMM distances needs).

For the scale data set (``python -m motion.data.blocks``, 4 motion types) at each
``--segments``: the HMMs the pipeline's ``hmm_models`` fits; then ``ap_hmm``'s policy
(:func:`motion.ap.policy.cluster`, the data set's defaults) on

- the dense eq. (4) similarity (``pairs = "all"``, what the pipeline does at these sizes today),
- the candidate pairs (``pairs = "candidates"``: the distance only for the pairs leveraged AP
  asks for, each segment's neighbours found by the trajectory proxy and NN-descent).

Each row: seconds for the distances (dense: all n^2; candidate pairs: the random pairs of the
median preference, the rest inside AP's rounds), seconds of AP, clusters, ARI against the
generator's 4 types and, where both ran, against dense AP. ``--skip-dense N`` leaves out the
dense run at N segments (10,008: 365-661 s of distances alone).

    .venv/bin/python benchmarks/hmm_pairs_at_scale.py [--segments 2400 10008] [--skip-dense 10008]

Writes benchmarks/results/hmm_pairs_at_scale.md.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
import warnings
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(1, str(Path(__file__).resolve().parents[1]))
from candidate_pairs import fitted_models  # noqa: E402
from common import write_results  # noqa: E402

RESULTS = Path(__file__).parent / "results" / "hmm_pairs_at_scale.md"


def measure(n_segments: int, dense: bool) -> list[dict]:
    """The rows of one size: dense (when asked) and candidate pairs."""
    from sklearn.metrics import adjusted_rand_score

    from motion.ap.engine import AffinityPropagationWarning
    from motion.ap.policy import cluster
    from motion.data.segmentation import true_labels
    from motion.models import MODEL_BY_ID
    from motion.settings import APSettings
    from motion.similarity.matrices import Similarity

    model = MODEL_BY_ID["hmm"]
    rows, labels = [], {}
    with tempfile.TemporaryDirectory(prefix="motion-hmm-pairs-") as folder:
        start = time.perf_counter()
        segments, fitted = fitted_models(n_segments, ["hmm"], Path(folder))
        fit_seconds = time.perf_counter() - start
        models, compare = fitted["hmm"]
        truth = true_labels(segments)
        ap = APSettings()
        for pairs in ("all", "candidates") if dense else ("candidates",):
            start = time.perf_counter()
            if pairs == "all":
                matrix = model.similarity(models, segments, compare).matrix
            else:
                matrix = model.candidate_pairs(models, segments, compare)
                matrix.random_pairs(20_000, seed=0)  # the median preference's sample
            distance_seconds = time.perf_counter() - start
            similarity = Similarity("hmm", matrix, segments, None, (), compare=compare)
            start = time.perf_counter()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", AffinityPropagationWarning)
                outcome = cluster(similarity, ap, step="ap_hmm")
            labels[pairs] = outcome.result.labels
            rows.append(
                {
                    "segments": n_segments,
                    "pairs": pairs,
                    "fit_s": fit_seconds,
                    "distance_s": distance_seconds,
                    "ap_s": time.perf_counter() - start,
                    "how": outcome.engine,
                    "clusters": outcome.result.n_clusters,
                    "ari_vs_truth": adjusted_rand_score(truth, outcome.result.labels),
                    "ari_vs_dense": (
                        adjusted_rand_score(labels["all"], outcome.result.labels)
                        if "all" in labels
                        else float("nan")
                    ),
                }
            )
            print(rows[-1], flush=True)
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--segments", type=int, nargs="+", default=[2400, 10008])
    parser.add_argument("--skip-dense", type=int, nargs="*", default=[10008])
    args = parser.parse_args()
    rows = []
    for n in args.segments:
        rows += measure(n, n not in args.skip_dense)
    table = [
        "| segments | pairs | HMM fits s | distances s | AP s | how | clusters | ARI vs truth "
        "| ARI vs dense AP |",
        "|---:|---|---:|---:|---:|---|---:|---:|---:|",
    ]
    for r in rows:
        table.append(
            f"| {r['segments']:,} | {r['pairs']} | {r['fit_s']:.0f} | {r['distance_s']:.0f} "
            f"| {r['ap_s']:.0f} | {r['how']} | {r['clusters']} | {r['ari_vs_truth']:.3f} "
            f"| {r['ari_vs_dense']:.3f} |"
        )
    notes = [
        "`python benchmarks/hmm_pairs_at_scale.py --segments "
        + " ".join(map(str, args.segments))
        + (f" --skip-dense {' '.join(map(str, args.skip_dense))}" if args.skip_dense else "")
        + "` (one run, this project's 2-core machine, nothing else running). `how`: the engine "
        "motion.ap.policy ran (dense, leveraged). Distances of candidate pairs: the "
        "median preference's random pairs before AP; the pairs AP's rounds ask for are in AP's "
        "seconds.",
    ]
    title = "The HMM branch on candidate pairs at the pipeline's preference"
    write_results(RESULTS, title, notes, table)


if __name__ == "__main__":
    main()

"""Benchmark: the distance baselines on the research sample, the rest given to the nearest
medoid, against the same baselines on every pair (issue 52, item 3: the size rule for HAC,
spectral clustering and K-medoids).

On the blocks scale data set (``python -m motion.data.blocks``, 4 true motion types) at
``--segments`` (2,400), every model's dense similarity as the pipeline computes it (the fused
one from its components'), AP by ``ap_<model>``'s policy for the number of clusters the
baselines are cut at (their default, ``n_clusters`` 0); then each of HAC single, complete,
average, spectral clustering and K-medoids (its settings' restarts)

- **full**: on every pair (what the pipeline runs today wherever the dense similarity fits);
- **sampled**: on the research sample (``RESEARCH_SAMPLE`` segments, seed ``RESEARCH_SEED``),
  every other segment given the cluster of its nearest sample medoid
  (:func:`motion.baselines.sampled.clustered_on_a_sample`).

Each row: seconds of both, ARI of both against the 4 types, ARI of sampled against full.

The rule, stated before the run: a baseline runs sampled above ``BASELINE_SAMPLE_ABOVE``
(5,000) segments, and on candidate pairs at any size (where it is skipped today), if at 2,400
segments on every model its sampled ARI against the 4 types is no more than 0.05 below its
full ARI. Its ARI against the full run is reported, not ruled on: on a single-linkage
hierarchy a few outliers move the cut (benchmarks/results/scale_whole_pipeline.md), so a
different answer can be the truer one. A baseline that fails stays as it is.

    .venv/bin/python benchmarks/baseline_samples.py [--segments 2400]

Writes benchmarks/results/baseline_samples.md.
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
from hmm_pairs_at_scale import similarity_of  # noqa: E402

RESULTS = Path(__file__).parent / "results" / "baseline_samples.md"
MODELS = ("dmp", "trajectory", "dtw", "rocket", "hmm", "fused")
SAMPLED = ("hac-single", "hac-complete", "hac-average", "spectral", "kmedoids")


def measure(n_segments: int) -> list[dict]:
    from sklearn.metrics import adjusted_rand_score
    from upath import UPath

    from motion.ap.engine import AffinityPropagationWarning
    from motion.ap.policy import cluster
    from motion.baselines.registry import BY_ID, Inputs
    from motion.baselines.sampled import baseline_on_a_sample
    from motion.data.segmentation import true_labels
    from motion.settings import RESEARCH_SAMPLE, RESEARCH_SEED, APSettings
    from motion.similarity.matrices import research_sample
    from resources.stored_values import load_value

    rows = []
    with tempfile.TemporaryDirectory(prefix="motion-baseline-samples-") as folder:
        segments, fitted = fitted_models(
            n_segments, [m for m in MODELS if m != "fused"], Path(folder)
        )
        name = f"blocks_x{n_segments // 24}"
        defaults = load_value(UPath(Path(folder) / "storage" / "capture" / name)).defaults
        truth = true_labels(segments)
        sample = research_sample(n_segments, RESEARCH_SAMPLE, RESEARCH_SEED)
        similarities = {}
        for model in MODELS:
            similarities[model] = similarity_of(model, fitted, segments, "all", defaults)
            S = similarities[model].matrix
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", AffinityPropagationWarning)
                ap = APSettings.resolve(defaults, model)  # the model's own preference
                k = cluster(similarities[model], ap, step=f"ap_{model}").result.n_clusters
            distances = Inputs.from_similarity(S).distances
            for baseline_id in SAMPLED:
                baseline = BY_ID[baseline_id]
                settings = baseline.settings()
                start = time.perf_counter()
                full = baseline.cluster(Inputs(distances), k, settings)
                full_seconds = time.perf_counter() - start
                start = time.perf_counter()
                sampled = baseline_on_a_sample(baseline, settings, k, S, sample)
                sampled_seconds = time.perf_counter() - start
                rows.append(
                    {
                        "model": model,
                        "baseline": baseline_id,
                        "k": k,
                        "full_s": full_seconds,
                        "sampled_s": sampled_seconds,
                        "full_ari": adjusted_rand_score(truth, full.labels),
                        "sampled_ari": adjusted_rand_score(truth, sampled.labels),
                        "sampled_vs_full": adjusted_rand_score(full.labels, sampled.labels),
                    }
                )
                print(rows[-1], flush=True)
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--segments", type=int, default=2400)
    args = parser.parse_args()
    rows = measure(args.segments)
    table = [
        "| model | baseline | K | full s | sampled s | full ARI | sampled ARI | sampled vs full "
        "| rule: sampled >= full - 0.05 |",
        "|---|---|---:|---:|---:|---:|---:|---:|---|",
    ]
    for r in rows:
        holds = r["sampled_ari"] >= r["full_ari"] - 0.05
        table.append(
            f"| {r['model']} | {r['baseline']} | {r['k']} | {r['full_s']:.2f} "
            f"| {r['sampled_s']:.2f} | {r['full_ari']:.3f} | {r['sampled_ari']:.3f} "
            f"| {r['sampled_vs_full']:.3f} | {'yes' if holds else 'NO'} |"
        )
    verdicts = []
    for baseline_id in SAMPLED:
        mine = [r for r in rows if r["baseline"] == baseline_id]
        failed = [r["model"] for r in mine if r["sampled_ari"] < r["full_ari"] - 0.05]
        verdicts.append(
            f"- {baseline_id}: "
            + (f"fails on {', '.join(failed)}" if failed else "holds on every model")
        )
    notes = [
        f"`python benchmarks/baseline_samples.py --segments {args.segments}` (one run, this "
        "project's 2-core machine). K: the clusters of AP by ap_<model>'s policy (the "
        "baselines' default cut). Sampled: the research sample (500 segments, seed 0), the "
        "rest to the nearest medoid. The rule is in the script's docstring, stated before the "
        "run.",
    ]
    write_results(
        RESULTS,
        "The distance baselines on the research sample",
        notes,
        table,
        ["## The rule", "", *verdicts],
    )


if __name__ == "__main__":
    main()

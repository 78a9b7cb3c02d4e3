"""Benchmark: the size-aware switch of ``ap_<model>`` on a real similarity. The scale data set
(``python -m motion.data.blocks OUT --copies N``) goes through the pipeline's capture, segments,
dmp_models and dmp_similarity (in-process, a throw-away instance); then, on that DMP
similarity, dense AP (what ``ap_dmp`` runs within the memory budget) and leveraged AP on the
matrix's columns with the pipeline's settings (what it runs over the budget:
LEVERAGED_CANDIDATES first candidates, LEVERAGED_PER_CLUSTER per cluster found, at the same
preference value), one after the other in this process.

Per size: seconds, clusters, candidates, ARI against dense AP and against the true labels.

    .venv/bin/python benchmarks/ap_switch.py [--segments 2400 9600]

Writes benchmarks/results/ap_switch.md.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(1, str(Path(__file__).resolve().parents[1]))
from common import pipeline_leveraged_ap, write_results  # noqa: E402

RESULTS = Path(__file__).parent / "results" / "ap_switch.md"


def dmp_similarity_of(segments: int, folder: Path):
    """The pipeline's DMP similarity of ``segments`` (a multiple of 24) scale segments."""
    import dagster as dg
    from upath import UPath

    from assets_defs.capture import capture
    from assets_defs.segments import segments as segments_asset
    from motion.data.blocks import write_blocks
    from motion.models import MODEL_BY_ID
    from pipelines.definitions import model_assets
    from resources.stored_values import load_value
    from tests.conftest import throwaway_resources

    copies = segments // 24
    name = f"blocks_x{copies}"
    write_blocks(folder / "data" / name, copies=copies)
    os.environ["MOTION_DATA_DIR"] = str(folder / "data")
    instance = dg.DagsterInstance.ephemeral()
    instance.add_dynamic_partitions("datasets", [name])
    assets = [capture, segments_asset, *model_assets(MODEL_BY_ID["dmp"])]
    result = dg.materialize(
        assets,
        selection=["capture", "segments", "dmp_models", "dmp_similarity"],
        partition_key=name,
        resources=throwaway_resources(folder),
        instance=instance,
    )
    assert result.success
    return load_value(UPath(folder / "storage" / "dmp_similarity" / name))


def measure(segments: int) -> dict:
    from sklearn.metrics import adjusted_rand_score

    from motion.ap.engine import AffinityPropagationWarning, affinity_propagation
    from motion.ap.leveraged import MatrixColumns, matrix_preference
    from motion.settings import LEVERAGED_SEED

    with tempfile.TemporaryDirectory(prefix="motion-ap-switch-") as name:
        similarity = dmp_similarity_of(segments, Path(name))
        S, truth = np.asarray(similarity.matrix), similarity.true_labels
        preference = matrix_preference(S, "median", seed=LEVERAGED_SEED)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", AffinityPropagationWarning)
            start = time.perf_counter()
            dense = affinity_propagation(S, preference=preference)
            dense_s = time.perf_counter() - start
            # dense AP against itself at another damping: how stable the partition is at all
            other = affinity_propagation(S, preference=preference, damping=0.8)
            start = time.perf_counter()
            ours, rounds = pipeline_leveraged_ap(MatrixColumns(S), preference)
            leveraged_s = time.perf_counter() - start
    return {
        "n": len(S),
        "dense_s": dense_s,
        "dense_clusters": dense.n_clusters,
        "dense_converged": dense.converged,
        "dense_ari_truth": adjusted_rand_score(truth, dense.labels),
        "leveraged_s": leveraged_s,
        "candidates": ", ".join(str(r.n_candidates) for r in rounds),
        "leveraged_clusters": ours.n_clusters,
        "leveraged_converged": ours.converged,
        "leveraged_ari_truth": adjusted_rand_score(truth, ours.labels),
        "ari_vs_dense": adjusted_rand_score(dense.labels, ours.labels),
        "dense_vs_dense": adjusted_rand_score(dense.labels, other.labels),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--segments", type=int, nargs="*", default=[2400, 9600])
    args = parser.parse_args()
    rows = []
    for segments in args.segments:
        row = measure(segments)
        rows.append(row)
        print(row, flush=True)
    table = [
        "| n | dense s | dense clusters | dense converged | dense ARI vs truth | leveraged s "
        "| candidates per round | leveraged clusters | leveraged converged "
        "| leveraged ARI vs truth | **ARI leveraged vs dense** "
        "| ARI dense (damping 0.8) vs dense |",
        "|---:|---:|---:|---|---:|---:|---|---:|---|---:|---:|---:|",
    ]
    for r in rows:
        table.append(
            f"| {r['n']:,} | {r['dense_s']:.1f} | {r['dense_clusters']} | "
            f"{r['dense_converged']} | {r['dense_ari_truth']:.3f} | {r['leveraged_s']:.1f} | "
            f"{r['candidates']} | {r['leveraged_clusters']} | {r['leveraged_converged']} | "
            f"{r['leveraged_ari_truth']:.3f} | **{r['ari_vs_dense']:.3f}** | "
            f"{r['dense_vs_dense']:.3f} |"
        )
    notes = [
        "The scale data set's DMP similarity (the pipeline's capture, segments, dmp_models, "
        "dmp_similarity); dense AP and leveraged AP with the pipeline's settings (1000 first "
        "candidates, then 25 per cluster found, 5 rounds, seed 0, float32 messages) at the same "
        "preference (the median of 200,000 random pairs); one run, one after the other, 2 cores."
    ]
    title = "ap_<model> over the memory budget: leveraged AP on the similarity's columns"
    footer = [
        "How to read it: the median preference over-splits the scale data set (22 and 62 "
        "clusters of 4 moves), so even dense AP's own partition moves with its damping (last "
        "column); the leveraged partition's agreement with dense AP is to be read against that, "
        "and its agreement with the truth beside dense AP's."
    ]
    write_results(RESULTS, title, notes, table, footer)


if __name__ == "__main__":
    main()

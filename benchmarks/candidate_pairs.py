"""Benchmark: candidate pairs against every pair, for the expensive distances (HMM, DTW). The
scale data set (``python -m motion.data.blocks OUT --copies N``) goes through the pipeline's
capture, segments and <model>_models (in-process, a throw-away instance); then, in this
process, one after the other:

- **every pair** (``pairs`` 'all', what ``<model>_similarity`` computes within the memory
  budget): the dense similarity, then dense AP at its median preference (what ``ap_<model>``
  runs);
- **candidate pairs** (``pairs`` 'candidates', or 'auto' over the budget): the model's
  candidate-pair source, then leveraged AP on it with the pipeline's settings
  (LEVERAGED_CANDIDATES first candidates, LEVERAGED_PER_CLUSTER per cluster, the median of
  random pairs as the preference), as ``ap_<model>`` runs it.

Per model and size: seconds of each part, the distances computed (pairs; the dense path n (n -
1) / 2), clusters, ARI of the candidate-pair partition against the dense one (and, for scale,
dense AP against itself at damping 0.8), and both against the true labels.

    .venv/bin/python benchmarks/candidate_pairs.py [--segments 2400 9600] [--models hmm dtw]

Writes benchmarks/results/candidate_pairs.md.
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

RESULTS = Path(__file__).parent / "results" / "candidate_pairs.md"


def fitted_models(segments: int, models: list[str], folder: Path) -> dict:
    """{model: (its fitted models, the segments, its similarity settings)} of ``segments`` (a
    multiple of 24) scale segments, fitted by the pipeline's assets."""
    from motion.data.blocks import write_blocks

    copies = segments // 24
    name = f"blocks_x{copies}"
    write_blocks(folder / "data" / name, copies=copies)
    return models_of(folder, name, models)


def models_of(folder: Path, name: str, models: list[str]):
    """(the segments, {model: (its fitted models, its similarity settings)}) of the data set
    ``folder/data/<name>``, fitted by the pipeline's assets (capture, segments,
    <model>_models)."""
    import dagster as dg
    from upath import UPath

    from assets_defs.capture import capture
    from assets_defs.segments import segments as segments_asset
    from motion.models import MODEL_BY_ID
    from pipelines.definitions import model_assets
    from resources.stored_values import load_value
    from tests.conftest import throwaway_resources

    os.environ["MOTION_DATA_DIR"] = str(folder / "data")
    instance = dg.DagsterInstance.ephemeral()
    instance.add_dynamic_partitions("datasets", [name])
    assets = [capture, segments_asset]
    for model in models:
        assets += model_assets(MODEL_BY_ID[model])
    result = dg.materialize(
        assets,
        selection=["capture", "segments", *(f"{m}_models" for m in models)],
        partition_key=name,
        resources=throwaway_resources(folder),
        instance=instance,
    )
    assert result.success
    found = load_value(UPath(folder / "storage" / "segments" / name))
    dataset = load_value(UPath(folder / "storage" / "capture" / name))
    fitted = {}
    for model in models:
        _, compare = MODEL_BY_ID[model].resolve(dataset.defaults)
        fitted[model] = (load_value(UPath(folder / "storage" / f"{model}_models" / name)), compare)
    return found, fitted


class Counting:
    """A PairDistances that counts the pairs asked of the one it wraps."""

    def __init__(self, inner):
        self.inner, self.n, self.count = inner, inner.n, 0

    def distances(self, rows, cols):
        self.count += len(rows) * len(cols)
        return self.inner.distances(rows, cols)

    def pairs(self, i, j):
        self.count += len(i)
        return self.inner.pairs(i, j)


def measure(model_id: str, models, segments, compare) -> dict:
    from sklearn.metrics import adjusted_rand_score

    from motion.ap.assignment import net_similarity
    from motion.ap.engine import AffinityPropagationWarning, affinity_propagation
    from motion.ap.leveraged import matrix_preference
    from motion.data.segmentation import true_labels
    from motion.models import MODEL_BY_ID
    from motion.settings import LEVERAGED_SEED
    from motion.similarity.candidate_pairs import pairs_preference

    model = MODEL_BY_ID[model_id]
    truth = true_labels(segments)
    n = len(segments)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AffinityPropagationWarning)
        start = time.perf_counter()
        S = model.similarity(models, segments, compare).matrix
        dense_distances_s = time.perf_counter() - start
        preference = matrix_preference(S, "median", seed=LEVERAGED_SEED)
        start = time.perf_counter()
        dense = affinity_propagation(S, preference=preference)
        dense_ap_s = time.perf_counter() - start
        other = affinity_propagation(S, preference=preference, damping=0.8)
        start = time.perf_counter()
        source = model.candidate_pairs(models, segments, compare)
        source.pairs_source = counting = Counting(source.pairs_source)
        source_s = time.perf_counter() - start
        start = time.perf_counter()
        value = pairs_preference(source, "median", seed=LEVERAGED_SEED)
        ours, rounds = pipeline_leveraged_ap(source, value)
        pairs_ap_s = time.perf_counter() - start
    # AP's objective of both partitions on the dense similarity at its preference
    pref = np.full(n, preference)
    dense_net = net_similarity(S, pref, dense.labels, dense.exemplars)
    pairs_net = net_similarity(S, pref, ours.labels, ours.exemplars)
    return {
        "model": model_id,
        "n": n,
        "dense_distances_s": dense_distances_s,
        "dense_ap_s": dense_ap_s,
        "dense_pairs": n * (n - 1) // 2,
        "dense_clusters": dense.n_clusters,
        "dense_ari_truth": adjusted_rand_score(truth, dense.labels),
        "dense_vs_dense": adjusted_rand_score(dense.labels, other.labels),
        "source_s": source_s,
        "pairs_ap_s": pairs_ap_s,
        "pairs_computed": counting.count,
        "candidates": ", ".join(str(r.n_candidates) for r in rounds),
        "pairs_clusters": ours.n_clusters,
        "pairs_ari_truth": adjusted_rand_score(truth, ours.labels),
        "ari_vs_dense": adjusted_rand_score(dense.labels, ours.labels),
        "dense_converged": dense.converged,
        "dense_net": dense_net,
        "pairs_net": pairs_net,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--segments", type=int, nargs="*", default=[2400])
    parser.add_argument("--models", nargs="*", default=["hmm", "dtw"])
    args = parser.parse_args()
    rows = []
    for size in args.segments:
        with tempfile.TemporaryDirectory(prefix="motion-candidate-pairs-") as name:
            segments, fitted = fitted_models(size, args.models, Path(name))
            for model_id, (models, compare) in fitted.items():
                row = measure(model_id, models, segments, compare)
                rows.append(row)
                print(row, flush=True)
    table = [
        "| model | n | every pair: distances s | dense AP s | converged | clusters | ARI vs truth "
        "| candidate pairs: source s | leveraged AP s (distances included) "
        "| pairs computed (every pair: n(n-1)/2) | candidates per round | clusters "
        "| ARI vs truth | **ARI vs every pair** | ARI dense (damping 0.8) vs dense "
        "| net similarity on the dense S: dense AP / candidate pairs |",
        "|---|---:|---:|---:|---|---:|---:|---:|---:|---|---|---:|---:|---:|---:|---|",
    ]
    for r in rows:
        table.append(
            f"| {r['model']} | {r['n']:,} | {r['dense_distances_s']:.1f} | {r['dense_ap_s']:.1f} "
            f"| {r['dense_converged']} | {r['dense_clusters']} | {r['dense_ari_truth']:.3f} "
            f"| {r['source_s']:.1f} "
            f"| {r['pairs_ap_s']:.1f} | {r['pairs_computed']:,} ({r['dense_pairs']:,}) "
            f"| {r['candidates']} | {r['pairs_clusters']} | {r['pairs_ari_truth']:.3f} "
            f"| **{r['ari_vs_dense']:.3f}** | {r['dense_vs_dense']:.3f} "
            f"| {r['dense_net']:,.1f} / {r['pairs_net']:,.1f} |"
        )
    notes = [
        "The scale data set's models (the pipeline's capture, segments, <model>_models, the "
        "data set's default settings); every pair: the model's dense similarity and dense AP "
        "at the median preference; candidate pairs: the model's source (HMM: sampling, own "
        "scores and the self-tuning scales among 30 proxy neighbours) and leveraged AP with "
        "the pipeline's settings (1000 first candidates, then 25 per cluster, 5 rounds, seed "
        "0) at the median of 20,000 random pairs. One run, one after the other, 2 cores.",
        "A computed pair of the dense path is counted once (the matrix is symmetric); of the "
        "candidate pairs, every (row, column) asked for, in the columns of each round, the "
        "exemplar columns, the refinement blocks and the sampled pairs.",
    ]
    title = "Candidate pairs against every pair (HMM, DTW)"
    footer = [
        "How to read it: leveraged AP asks for about rounds x candidates x n distances, so "
        "candidate pairs cost fewer distances than every pair only where n is well above 5 "
        "x the candidates (1,000 at first, then 25 per cluster found); the point of the path "
        "is the sizes where every pair does not fit at all. The partitions' agreement with "
        "every pair's is to be read against dense AP's with itself at another damping (the "
        "last ARI column) and beside both paths' agreement with the truth."
    ]
    write_results(RESULTS, title, notes, table, footer)


if __name__ == "__main__":
    main()

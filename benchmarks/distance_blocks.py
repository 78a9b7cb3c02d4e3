"""Benchmark: the HMM and DTW similarities of the scale data set (``python -m motion.data.blocks OUT
--copies N``) computed in the step's own process and in blocks on a local Dask cluster
(``distributed.LocalCluster``, two worker processes of one thread each on this machine), the
way ``<model>_similarity`` computes them with ``scheduler_address`` set. The models are
fitted once, in this process; then each similarity twice, one after the other.

Per size and model: seconds in-process, seconds on the cluster (its start-up not included),
the blocks, and the largest difference between the two matrices. Then the same on candidate
pairs, as ``<model>_similarity`` (``pairs: candidates``) and ``ap_<model>`` compute them: the
model's candidate-pair source (the HMM's scale search), then leveraged AP at the pipeline's
settings, in-process and with the asks of 100,000 pairs or more on the cluster
(:class:`motion.similarity.pair_distances.RunnerPairs`); whether labels and exemplars are the same.

    .venv/bin/python benchmarks/distance_blocks.py [--segments 2400]

Writes benchmarks/results/distance_blocks.md.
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
from common import pipeline_leveraged_ap, write_results  # noqa: E402

RESULTS = Path(__file__).parent / "results" / "distance_blocks.md"


def fitted(segments: int, folder: Path):
    """The scale data set's segments and, per model (hmm, dtw), its fitted models and the
    similarity settings, as the pipeline makes them by default."""
    from motion.data.blocks import write_blocks
    from motion.data.segmentation import segment_dataset, settings_for
    from motion.models import MODEL_BY_ID
    from motion.models.datasets import load_dataset

    copies = segments // 24
    write_blocks(folder / "blocks", copies=copies)
    dataset = load_dataset(folder / "blocks")
    found = segment_dataset(dataset, settings_for(dataset))
    models = {}
    for model_id in ("hmm", "dtw"):
        model = MODEL_BY_ID[model_id]
        fit = model.fit(found, model.fit_settings(), dataset.channels)
        models[model_id] = (model, fit, model.similarity_settings())
    return found, models


class CountingRunner:
    """A runner that counts the tasks it passes on to another."""

    def __init__(self, inner):
        self.inner, self.tasks = inner, 0

    def run(self, function, blocks, shared=()):
        self.tasks += len(blocks)
        return self.inner.run(function, blocks, shared)


def candidate_pairs_here_and_there(model, fit, found, settings, runner) -> dict:
    """Seconds of the candidate-pair source plus leveraged AP in this process and with
    ``runner``; whether the answers are the same."""
    from motion.settings import LEVERAGED_SEED
    from motion.similarity.candidate_pairs import pairs_preference

    def clustered(on):
        start = time.perf_counter()
        source = model.candidate_pairs(fit, found, settings, runner=on)
        with source.computed_by(on):
            result, _ = pipeline_leveraged_ap(
                source, pairs_preference(source, "median", seed=LEVERAGED_SEED)
            )
        return source, result, time.perf_counter() - start

    here, here_result, here_s = clustered(None)
    counting = CountingRunner(runner)
    there, there_result, there_s = clustered(counting)
    scales = (
        0.0
        if here.scales is None
        else float(np.max(np.abs(here.scales - there.scales) / here.scales))
    )
    return {
        "here_s": here_s,
        "there_s": there_s,
        "tasks": counting.tasks,
        "same": bool(
            np.array_equal(here_result.labels, there_result.labels)
            and np.array_equal(here_result.exemplars, there_result.exemplars)
        ),
        "scale_difference": scales,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--segments", type=int, nargs="*", default=[2400])
    args = parser.parse_args()
    from distributed import Client, LocalCluster

    from resources.distance_workers import DaskBlocks

    rows, pair_rows = [], []
    with (
        LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address="127.0.0.1:0"
        ) as cluster,
        Client(cluster) as client,
    ):
        runner = DaskBlocks(client)
        for segments in args.segments:
            with tempfile.TemporaryDirectory(prefix="motion-distance-blocks-") as name:
                found, models = fitted(segments, Path(name))
                for model_id, (model, fit, settings) in models.items():
                    start = time.perf_counter()
                    here = model.similarity(fit, found, settings).matrix
                    here_s = time.perf_counter() - start
                    start = time.perf_counter()
                    there = model.similarity(fit, found, settings, runner=runner).matrix
                    there_s = time.perf_counter() - start
                    row = {
                        "n": len(found),
                        "model": model_id,
                        "here_s": here_s,
                        "there_s": there_s,
                        "equal": bool(np.array_equal(here, there)),
                        "difference": float(np.max(np.abs(here - there))),
                    }
                    rows.append(row)
                    print(row, flush=True)
                    pair_row = candidate_pairs_here_and_there(model, fit, found, settings, runner)
                    pair_rows.append({"n": len(found), "model": model_id, **pair_row})
                    print(pair_rows[-1], flush=True)
    table = [
        "| n | model | in-process s | LocalCluster (2 workers) s | ratio | bit-equal "
        "| largest difference |",
        "|---:|---|---:|---:|---:|---|---:|",
    ]
    for r in rows:
        table.append(
            f"| {r['n']:,} | {r['model']} | {r['here_s']:.1f} | {r['there_s']:.1f} | "
            f"{r['there_s'] / r['here_s']:.2f} | {r['equal']} | {r['difference']:.1e} |"
        )
    notes = [
        "The scale data set's HMM and DTW similarities with the settings classes' defaults "
        "(not the data set's `dataset.toml`), computed in "
        "this process and then in blocks (HMM: 512 sampled sequences a block; DTW: about "
        "200,000 pairs a block) on a `distributed.LocalCluster` of two worker processes with "
        "one thread each, started before the timing; one run, one after the other, on a "
        "2-core machine, so the cluster has the same two cores as this process."
    ]
    table += [
        "",
        "Candidate pairs (`pairs: candidates`): the source and leveraged AP, as "
        "`<model>_similarity` and `ap_<model>` run them.",
        "",
        "| n | model | in-process s | LocalCluster (2 workers) s | ratio | tasks sent "
        "| same labels and exemplars | largest relative scale difference |",
        "|---:|---|---:|---:|---:|---:|---|---:|",
    ]
    for r in pair_rows:
        table.append(
            f"| {r['n']:,} | {r['model']} | {r['here_s']:.1f} | {r['there_s']:.1f} | "
            f"{r['there_s'] / r['here_s']:.2f} | {r['tasks']:,} | {r['same']} "
            f"| {r['scale_difference']:.1e} |"
        )
    title = "The distances in blocks on a local Dask cluster"
    footer = [
        "How to read it: on one machine the cluster has no cores the process lacks. The DTW "
        "distances run on one thread in-process (the pipeline runs steps side by side), so two "
        "workers beat it; the HMM scoring in-process uses numba's threads on both cores, and "
        "the cluster adds the transfer of every block's log-likelihoods (512 x n floats), so "
        "it is about even here. What the blocks are for is more machines: the pair count stays "
        "n^2 either way.",
        "",
        "On candidate pairs only asks of 100,000 pairs or more go to the cluster (AP's columns; "
        "the HMM's scale search at these sizes asks for fewer per round and stays in the "
        "process), so the rest of leveraged AP (its messages, the refinement) runs in the "
        "process either way. The HMM's tasks run on one thread per worker where the process "
        "uses both cores, and the answers (labels, exemplars) are the same.",
    ]
    write_results(RESULTS, title, notes, table, footer)


if __name__ == "__main__":
    main()

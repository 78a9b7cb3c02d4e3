"""Benchmark: does AP's label-free preference give the same groups at any size?

The blocks scale data set repeats the same four motion types (``python -m motion.data.blocks OUT
--copies N``: N x 24 segments). For each size and model, AP on the model's dense similarity
at three preferences, each chosen by the model's own label-free rule (its library default:
``silhouette`` for rocket, trajectory, dtw and fused, ``median`` for dmp and hmm):

- ``full``: the rule on every segment (today's dense default; the silhouette sweep costs 80 AP
  runs on all n, so it is left out above ``--full-up-to`` segments);
- ``sample``: the rule on a seeded sample of ``--sample`` segments, the value used as it is
  (what leveraged AP did above the research sample);
- ``sample x n/m``: the same value scaled by n / m. AP's net similarity grows with the number of
  members a split improves, while each exemplar costs the preference once, so at a fixed
  preference the cluster count grows with n; scaling the preference with n keeps the balance of
  the sample (the rule issue 39 proposes).

Then the same rules on the four shared data sets with a sample of ``--shared-sample``
segments (below their own sizes, so the rule is exercised where the full-size choice is known):
the ARI of ``sample x n/m`` against ``full``.

    .venv/bin/python benchmarks/size_invariant_preference.py [--copies 1 10 100 400]
        [--models rocket dmp] [--sample 500] [--shared-sample 120]

Writes benchmarks/results/size_invariant_preference.md.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(1, str(Path(__file__).resolve().parents[1]))
from common import write_results  # noqa: E402

from motion.ap.engine import affinity_propagation  # noqa: E402
from motion.ap.preference import resolve_preference
from motion.ap.sweep import numeric_preference  # noqa: E402
from motion.data.blocks import write_blocks  # noqa: E402
from motion.data.metrics import scores  # noqa: E402
from motion.data.segmentation import SegmentationSettings, segment_dataset, true_labels  # noqa: E402
from motion.library.build import segmentation_for  # noqa: E402
from motion.models import MODEL_BY_ID, fit_and_compare  # noqa: E402
from motion.models.datasets import load_dataset  # noqa: E402
from motion.settings import APSettings  # noqa: E402
from motion.similarity.matrices import research_sample  # noqa: E402

RESULTS = Path(__file__).parent / "results" / "size_invariant_preference.md"
SHARED = ("blocks", "lasa", "lasa_multi", "natops")


def similarity_of(dataset_dir: Path, model: str):
    """The model's dense similarity (n, n), the true labels and the data set's defaults."""
    dataset = load_dataset(dataset_dir)
    segments = segment_dataset(dataset, segmentation_for(dataset) or SegmentationSettings())
    fitted = fit_and_compare(MODEL_BY_ID[model], segments, dataset.defaults, dataset.channels)
    return fitted[model][1].matrix, true_labels(segments), dataset.defaults


def chosen_on(S: np.ndarray, mode, sample, options) -> float:
    """The model's own label-free rule on the segments ``sample`` (None: all) of ``S``."""
    block = S if sample is None else S[np.ix_(sample, sample)]
    value, _ = numeric_preference(block, mode, **options)
    if isinstance(value, str):
        value = float(resolve_preference(block, value)[0])
    return float(value)


def ap_row(S, truth, preference, params) -> dict:
    start = time.perf_counter()
    result = affinity_propagation(S, **{**params, "preference": preference})
    seconds = time.perf_counter() - start
    found = scores(result.labels, truth) if truth is not None else {}
    return {
        "clusters": result.n_clusters,
        "ari": found.get("ari", float("nan")),
        "ap_seconds": seconds,
    }


def measure(S, truth, model, sample_size, with_full, seed=0) -> list[dict]:
    n = len(S)
    # the library's rule for the model (blocks' dataset.toml fixes dmp's preference at -0.73,
    # a number chosen at 24 segments: not a rule)
    ap = APSettings.resolve({}, model)
    mode, options, params = ap.preference, ap.options(), ap.params()
    sample = research_sample(n, sample_size, seed)
    m = n if sample is None else len(sample)
    rows = []
    rules = [("sample", 1.0), ("sample x n/m", n / m)]
    if with_full:
        rules.insert(0, ("full", None))
    for rule, scale in rules:
        start = time.perf_counter()
        if scale is None:
            value = chosen_on(S, mode, None, options)
        else:
            value = chosen_on(S, mode, sample, options) * scale
        choose = time.perf_counter() - start
        rows.append(
            {
                "model": model,
                "mode": mode,
                "n": n,
                "m": m,
                "rule": rule,
                "preference": value,
                "choose_seconds": choose,
                **ap_row(S, truth, value, params),
            }
        )
    return rows


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--copies", type=int, nargs="+", default=[1, 10, 100, 400])
    parser.add_argument("--models", nargs="+", default=["rocket", "dmp"])
    parser.add_argument("--sample", type=int, default=500)
    parser.add_argument("--shared-sample", type=int, default=120)
    parser.add_argument("--full-up-to", type=int, default=2400)
    parser.add_argument("--data", type=Path, default=Path(__file__).resolve().parents[1] / "data")
    args = parser.parse_args(argv)

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for copies in args.copies:
            folder = Path(tmp) / f"blocks_x{copies}"
            write_blocks(folder, copies=copies)
            for model in args.models:
                S, truth, _ = similarity_of(folder, model)
                found = measure(S, truth, model, args.sample, len(S) <= args.full_up_to)
                for row in found:
                    row["data"] = f"blocks x {copies}"
                    print(row, flush=True)
                rows += found
                del S
    shared_rows = []
    for name in SHARED:
        folder = args.data / name
        if not folder.is_dir():
            print(f"{folder}: missing, left out", flush=True)
            continue
        for model in args.models:
            S, truth, _ = similarity_of(folder, model)
            found = measure(S, truth, model, args.shared_sample, True)
            for row in found:
                row["data"] = name
                print(row, flush=True)
            shared_rows += found

    columns = [
        "data",
        "model",
        "mode",
        "n",
        "m",
        "rule",
        "preference",
        "clusters",
        "ari",
        "choose_seconds",
        "ap_seconds",
    ]
    table = pd.DataFrame(rows).reindex(columns=columns)
    shared = pd.DataFrame(shared_rows).reindex(columns=columns)
    command = (
        f"`python benchmarks/size_invariant_preference.py --copies "
        f"{' '.join(map(str, args.copies))} --models {' '.join(args.models)} --sample "
        f"{args.sample} --shared-sample {args.shared_sample} --full-up-to {args.full_up_to}` "
        "(one run, this project's 2-core machine). `full` is left out above --full-up-to "
        "segments: the silhouette sweep on every segment is 80 dense AP runs (at 2,400 "
        "segments more than 10 minutes a model). At most `--sample` segments `sample` is the "
        "rule on every segment (its sweep remembered from `full`, hence its short time)."
    )
    write_results(
        RESULTS,
        "Size-invariant preference",
        [command, "", "## The blocks scale data set (4 true motion types at every size)"],
        [table.round(4).to_markdown(index=False)],
        [
            "## The shared data sets, the rule on a sample below their size",
            "",
            shared.round(4).to_markdown(index=False),
        ],
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())

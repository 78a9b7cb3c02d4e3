"""Experiment: random-convolution features of the standardised trajectories, variant by
variant, on the four shared data sets (issue 36, item 1): which kernels (MiniRocket,
MultiRocket), how many, how many PCA dimensions, and plain or squared distance.

Each segment is resampled to 50 frames and standardised per channel over the data set (the
trajectory model's series, :mod:`motion.data.standardise`); sktime's transform (seeded) turns the
series into features, which are standardised and reduced by PCA; the similarity is minus the
(squared) Euclidean distance. For every variant: AP at the median and at the silhouette-chosen
preference (label-free), AP at the true K, Ward and K-means at the true K; ARI against the
labels, and the seconds of the features.

The rule (stated before measuring; the model's label-free preference is decided after its
features, so both label-free answers count): per data set the score is ((AP at the median + AP
at the silhouette) / 2 + AP at the true K) / 2; the variant with the highest mean score over the
four shared sets is the model's default, among the variants never more than 0.05 below the
trajectory model's score on any set; means within 0.005 of the best (the report's TIE) are a
tie, which the variant with the fewest seconds of features wins.

    .venv/bin/python benchmarks/rocket_features.py [--datasets blocks,lasa] [--quick]
    .venv/bin/python benchmarks/rocket_features.py --from-csv   # the tables again, no run

Writes benchmarks/results/rocket_features.md (and .csv).
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(1, str(Path(__file__).resolve().parents[1]))
from common import write_results  # noqa: E402

from motion.ap.engine import affinity_propagation  # noqa: E402
from motion.ap.sweep import numeric_preference  # noqa: E402
from motion.ap.target_k import preference_for_k
from motion.baselines.clusterers import hac, kmeans  # noqa: E402
from motion.data.metrics import scores  # noqa: E402
from motion.data.segmentation import segment_dataset, true_labels  # noqa: E402
from motion.data.standardise import Standardiser, standardised_trajectory  # noqa: E402
from motion.library import segmentation_for  # noqa: E402
from motion.models.datasets import load_dataset  # noqa: E402
from motion.settings import SegmentationSettings  # noqa: E402
from motion.similarity.matrices import negative_euclidean  # noqa: E402
from reports.verdicts import TIE  # noqa: E402
from resources.paths import data_root  # noqa: E402

RESULTS = Path(__file__).parent / "results" / "rocket_features.md"
DATASETS = ("blocks", "lasa", "lasa_multi", "natops")
N_FRAMES = 50
SEED = 0


def series(dataset_name: str):
    """The data set's segments as (n, C, N_FRAMES) standardised series, and their labels."""
    dataset = load_dataset(data_root() / dataset_name)
    segmentation = segmentation_for(dataset) or SegmentationSettings()
    segments = segment_dataset(dataset, segmentation)
    standardiser = Standardiser.fit([s.values for s in segments])
    X = np.stack([standardised_trajectory(s.values, standardiser, N_FRAMES).T for s in segments])
    return X, true_labels(segments)


def rocket_features(X: np.ndarray, kernels: str, n_kernels: int) -> np.ndarray:
    from sktime.transformations.rocket import MiniRocketMultivariate, MultiRocketMultivariate

    if kernels == "minirocket":
        transform = MiniRocketMultivariate(num_kernels=n_kernels, random_state=SEED)
    else:
        transform = MultiRocketMultivariate(num_kernels=n_kernels, random_state=SEED)
    return np.asarray(transform.fit_transform(X), dtype=float)


def reduced(raw: np.ndarray, n_components: float) -> np.ndarray:
    from sklearn.decomposition import PCA
    from sklearn.preprocessing import StandardScaler

    scaled = StandardScaler().fit_transform(raw)
    components = n_components if n_components < 1 else min(int(n_components), *scaled.shape)
    return PCA(n_components=components, svd_solver="full").fit_transform(scaled)


def measure(features: np.ndarray, truth: np.ndarray, squared: bool) -> dict:
    S = negative_euclidean(features, squared=squared)
    k = len(set(truth))
    row = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        median = affinity_propagation(S, preference="median")
        row["median: K"], row["median"] = median.n_clusters, scores(median.labels, truth)["ari"]
        value, choice = numeric_preference(S, "silhouette")
        chosen = affinity_propagation(S, preference=value)
        row["silhouette: K"] = chosen.n_clusters
        row["silhouette"] = scores(chosen.labels, truth)["ari"]
        row["AP at K"] = scores(preference_for_k(S, k).result.labels, truth)["ari"]
    row["ward at K"] = scores(hac("ward", k, features=features).labels, truth)["ari"]
    row["kmeans at K"] = scores(kmeans(features, k, n_runs=10).labels, truth)["ari"]
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--datasets", default=",".join(DATASETS))
    parser.add_argument("--quick", action="store_true", help="2,000 MiniRocket kernels only")
    parser.add_argument(
        "--from-csv", action="store_true", help="the report from the last run's CSV, no run"
    )
    args = parser.parse_args()
    if args.from_csv:
        report(pd.read_csv(RESULTS.with_suffix(".csv")))
        return
    variants = [("minirocket", 2000)]
    if not args.quick:
        variants += [("minirocket", 10000), ("multirocket", 2000), ("multirocket", 10000)]
    rows = []
    for name in args.datasets.split(","):
        X, truth = series(name)
        trajectory = X.transpose(0, 2, 1).reshape(len(X), -1)
        rows.append(
            {"dataset": name, "variant": "trajectory (-d)", "seconds": 0.0}
            | measure(trajectory, truth, squared=False)
        )
        for kernels, n_kernels in variants:
            start = time.perf_counter()
            raw = rocket_features(X, kernels, n_kernels)
            transform_seconds = time.perf_counter() - start
            for n_components in (10, 20, 50, 0.9):
                start = time.perf_counter()
                features = reduced(raw, n_components)
                seconds = transform_seconds + time.perf_counter() - start
                for squared in (True, False):
                    variant = (
                        f"{kernels} {n_kernels} pca {n_components:g} {'-d²' if squared else '-d'}"
                    )
                    row = {"dataset": name, "variant": variant, "seconds": round(seconds, 2)}
                    row |= {"dims": features.shape[1]} | measure(features, truth, squared)
                    rows.append(row)
                    print(row, flush=True)
    table = pd.DataFrame(rows)
    table.to_csv(RESULTS.with_suffix(".csv"), index=False)
    report(table)


def report(table: pd.DataFrame) -> None:
    """The rule of the module docstring applied to the measured rows, and the report."""
    table = table.copy()
    table["score"] = ((table["median"] + table["silhouette"]) / 2 + table["AP at K"]) / 2
    pivot = table.pivot_table(index="variant", columns="dataset", values="score")
    reference = pivot.loc["trajectory (-d)"]
    pivot["mean"] = pivot.mean(axis=1)
    pivot["worst vs trajectory"] = (pivot.drop(columns="mean") - reference).min(axis=1)
    pivot["seconds"] = table.groupby("variant")["seconds"].sum()
    candidates = pivot[(pivot.index != "trajectory (-d)") & (pivot["worst vs trajectory"] >= -0.05)]
    best = candidates["mean"].max()
    tied = candidates[candidates["mean"] >= best - TIE]
    chosen = tied["seconds"].idxmin()
    write_results(
        RESULTS,
        "Random-convolution features (issue 36)",
        [
            __doc__.split("\n\n")[1],
            "",
            __doc__.split("\n\n")[2],
            "",
            "One run on the 2-core "
            "machine (with another benchmark beside it: the seconds are for comparison only).",
        ],
        [table.round(3).to_markdown(index=False)],
        [
            "",
            "Score per data set (see the rule), its mean, the worst difference to the trajectory "
            "model, and the seconds of the features over the data sets:",
            "",
            pivot.sort_values("mean", ascending=False).round(3).to_markdown(),
            "",
            f"Best mean {best:.3f}; within {TIE} of it: "
            + ", ".join(f"`{v}`" for v in tied.index)
            + f". **Chosen: `{chosen}`** (the fewest seconds among them).",
        ],
    )


if __name__ == "__main__":
    main()

"""Every motion model x label-free criterion on the seven shared data sets: what the default
number of groups (AP's preference) and the headline model are chosen by (issue 48).

The criteria are those of :mod:`motion.ap.label_free` (median, silhouette, plateau, gap,
prediction strength, consensus, silhouette+plateau), each stated there before it was measured.
Beside each model's configured similarity, the models with feature vectors (dmp, trajectory,
rocket) are measured with minus the *squared* Euclidean distance too (rows ``<model>²``):
the similarity's form moves the answer as much as the criterion does.

The rules, stated in issue 48 before this ran:

1. Per model, its default criterion is the one with the smallest mean shortfall over the seven
   sets, (the model's best ARI at the true K) - (ARI at the criterion), among the criteria that
   are on no set more than LOSS (0.05) below the median. The best ARI at the true K is the
   highest of AP at K and every baseline at K (HAC single, complete, average, Ward; K-means;
   K-medoids; spectral) on that similarity.
2. The headline (issue 36's rule on the seven sets): the highest mean over the sets of
   (ARI at the model's default + AP at the true K) / 2, among the models never more than
   HEADLINE_MARGIN below the DMP weights on any set.

The data: blocks, lasa and lasa_multi from data/; natops, racketsports, gunpoint and the
pendigits sample (30 cases per digit, seed 0: its README) imported from ../shared/data with the
UEA importer into ``--cache`` (git-ignored). Everything runs outside Dagster, with the
library's functions (motion.models.fit_and_compare's fits, motion.ap.sweep, motion.ap.target_k,
motion.baselines.registry), every data set's own dataset.toml defaults.

    .venv/bin/python benchmarks/label_free.py [--datasets natops,gunpoint] [--cache DIR]

Writes benchmarks/results/label_free.md and label_free.csv (one row per data set x model x
criterion); a data set's rows are kept in the cache, so a second run only redoes what is
missing (``--fresh`` redoes everything).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(1, str(ROOT))
from common import write_results  # noqa: E402

from motion.ap.engine import AffinityPropagationWarning, affinity_propagation  # noqa: E402
from motion.ap.label_free import CRITERIA, candidates, choose, consensus_k  # noqa: E402
from motion.ap.sweep import sweep_preferences  # noqa: E402
from motion.ap.target_k import preference_for_k  # noqa: E402
from motion.baselines.registry import Inputs, baselines_for  # noqa: E402
from motion.data.metrics import scores  # noqa: E402
from motion.data.segmentation import segment_dataset, true_labels  # noqa: E402
from motion.library.build import segmentation_for  # noqa: E402
from motion.models import MOTION_MODELS, in_dependency_order  # noqa: E402
from motion.models.datasets import load_dataset  # noqa: E402
from motion.settings import (  # noqa: E402
    HEADLINE_MARGIN,
    SWEEP_POINTS,
    APSettings,
    SegmentationSettings,
)
from motion.similarity.matrices import Similarity, negative_euclidean  # noqa: E402
from reports.verdicts import LABEL_FREE_LOSS as LOSS  # noqa: E402
from reports.verdicts import label_free_headline, label_free_rule  # noqa: E402

RESULTS = Path(__file__).parent / "results" / "label_free.md"
SHARED = ROOT.parent / "shared" / "data"
DATASETS = (
    "blocks",
    "lasa",
    "lasa_multi",
    "natops",
    "racketsports",
    "gunpoint",
    "pendigits",
)
# the UEA imports: files, fps, extra importer arguments (their READMEs)
IMPORTS = {
    "natops": (["NATOPS_TRAIN.ts", "NATOPS_TEST.ts"], 30, []),
    "racketsports": (["RacketSports_TRAIN.ts", "RacketSports_TEST.ts"], 10, []),
    "gunpoint": (["GunPoint_TRAIN.ts", "GunPoint_TEST.ts"], 30, []),
    "pendigits": (["PenDigits.ts"], 8, ["--per-class", "30", "--seed", "0"]),
}
# dataset.toml [defaults] for an imported set: pendigits' 8 points are below the capture check's
# library default of 10 frames (its README: a set that tests very short series)
IMPORT_DEFAULTS = {"pendigits": "\n[defaults]\nmin_frames = 8\n"}
SQUARED_FORMS = ("dmp", "trajectory", "rocket")


def dataset_folder(name: str, cache: Path) -> Path:
    """The data set's folder: data/<name> when it is there, else imported into ``cache``."""
    own = ROOT / "data" / name
    if own.is_dir():
        return own
    folder = cache / "data" / name
    if not folder.is_dir():
        files, fps, extra = IMPORTS[name]
        inputs = [str(SHARED / name / f) for f in files]
        subprocess.run(
            [sys.executable, "-m", "motion.importers.uea", str(folder), *inputs, "--fps", str(fps)]
            + extra,
            check=True,
            cwd=ROOT,
        )
        if name in IMPORT_DEFAULTS:
            with open(folder / "dataset.toml", "a") as toml:
                toml.write(IMPORT_DEFAULTS[name])
    return folder


def similarities(dataset) -> tuple[np.ndarray, dict[str, tuple[np.ndarray, np.ndarray | None]]]:
    """The true labels and {model (or '<model>²'): (S, features)} of every model."""
    segments = segment_dataset(dataset, segmentation_for(dataset) or SegmentationSettings())
    done = {}
    for model in in_dependency_order(list(MOTION_MODELS)):
        start = time.perf_counter()
        fit_settings, similarity_settings = model.resolve(dataset.defaults)
        upstream = {
            used: Similarity(used, done[used].matrix, segments, done[used].features, ())
            for used in model.uses
        }
        models = model.fit(segments, fit_settings, dataset.channels, None, upstream)
        done[model.id] = model.similarity(models, segments, similarity_settings)
        print(f"  {model.id}: {time.perf_counter() - start:.1f} s", flush=True)
    found = {m: (s.matrix, s.features) for m, s in done.items()}
    for model in SQUARED_FORMS:
        features = done[model].features
        found[f"{model}²"] = (negative_euclidean(features, squared=True), features)
    return true_labels(segments), found


def branch_similarities(names: list[str], cache: Path):
    """For each named shared set, fitted in turn: (data set name, its true labels, model id, S)
    of every pipeline branch (not the squared forms, which are this script's own)."""
    for name in names:
        dataset = load_dataset(dataset_folder(name, cache))
        print(f"{name}: fitting", flush=True)
        truth, found = similarities(dataset)
        for model, (S, _) in found.items():
            if "²" not in model:
                yield name, truth, model, S


def best_at_k(S, features, truth, k: int, has_features: bool) -> tuple[float, str, float]:
    """AP at K's ARI, and the best ARI at K over AP and the baselines, with its algorithm."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ap = scores(preference_for_k(S, k).result.labels, truth)["ari"]
        best, which = ap, "ap"
        inputs = Inputs.from_similarity(S, features)
        for baseline in baselines_for(has_features):
            labels = baseline.cluster(inputs, k, baseline.settings()).labels
            ari = scores(labels, truth)["ari"]
            if ari > best + 1e-12:
                best, which = ari, baseline.id
    return ap, which, best


def measure(name: str, folder: Path) -> pd.DataFrame:
    """One data set's rows: every model (and squared form) x criterion."""
    dataset = load_dataset(folder)
    print(f"{name}: fitting", flush=True)
    truth, found = similarities(dataset)
    k_true = len(np.unique(truth))
    options = APSettings().options()
    sweeps, found_candidates = {}, {}
    for model, (S, _) in found.items():
        sweeps[model] = sweep_preferences(S, SWEEP_POINTS, truth, **options)
        found_candidates[model] = candidates(sweeps[model])
    # evidence accumulation over the configured models' candidates (not the squared forms)
    ensemble = [c.labels for m, cs in found_candidates.items() if "²" not in m for c in cs]
    consensus, consensus_labels = consensus_k(ensemble)
    rows = []
    for model, (S, features) in found.items():
        start = time.perf_counter()
        sweep = sweeps[model]
        has_features = features is not None
        ap_k, best_which, best_k = best_at_k(S, features, truth, k_true, has_features)
        for criterion in CRITERIA:
            began = time.perf_counter()
            preference, details = choose(
                criterion, S, sweep, found_candidates[model], consensus=consensus, **options
            )
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", AffinityPropagationWarning)
                result = affinity_propagation(S, preference=preference, **options)
            rows.append(
                {
                    "dataset": name,
                    "model": model,
                    "true K": k_true,
                    "criterion": criterion,
                    "K": result.n_clusters,
                    "ARI": scores(result.labels, truth)["ari"],
                    "AP at K": ap_k,
                    "best at K": best_k,
                    "best at K by": best_which,
                    "best on the sweep": float(np.nanmax(sweep.table["ari"])),
                    "criterion K": details.get("criterion_k", np.nan),
                    "seconds": time.perf_counter() - began,
                }
            )
        print(f"  {model}: criteria {time.perf_counter() - start:.1f} s", flush=True)
    rows.append(
        {
            "dataset": name,
            "model": "consensus partition",
            "true K": k_true,
            "criterion": "consensus",
            "K": consensus,
            "ARI": scores(consensus_labels, truth)["ari"],
        }
    )
    return pd.DataFrame(rows)


def markdown(frame: pd.DataFrame) -> list[str]:
    return frame.to_markdown(index=False, floatfmt=".3f").splitlines()


def shared_sets_parser(description: str) -> argparse.ArgumentParser:
    """The command line of a benchmark on the seven shared sets: ``--datasets`` (comma-
    separated names, default all of DATASETS) and ``--cache`` (where the UEA sets are imported,
    made if missing by :func:`parsed`)."""
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--datasets", default=",".join(DATASETS))
    parser.add_argument("--cache", type=Path, default=ROOT / ".label_free")
    return parser


def parsed(parser: argparse.ArgumentParser) -> argparse.Namespace:
    """``parser``'s arguments, the cache folder made."""
    args = parser.parse_args()
    args.cache.mkdir(exist_ok=True)
    return args


def main() -> None:
    parser = shared_sets_parser(__doc__.splitlines()[0])
    parser.add_argument("--fresh", action="store_true", help="measure every data set again")
    args = parsed(parser)
    frames = []
    started = time.perf_counter()
    for name in args.datasets.split(","):
        stored = args.cache / f"{name}.csv"
        if stored.exists() and not args.fresh:
            frames.append(pd.read_csv(stored))
            continue
        began = time.perf_counter()
        frame = measure(name, dataset_folder(name, args.cache))
        frame.to_csv(stored, index=False)
        print(f"{name}: {time.perf_counter() - began:.0f} s", flush=True)
        frames.append(frame)
    table = pd.concat(frames, ignore_index=True)
    table.to_csv(RESULTS.with_suffix(".csv"), index=False)
    measured = table[table["model"] != "consensus partition"]
    wide = measured.pivot_table(
        index=["dataset", "model"], columns="criterion", values="ARI", sort=False
    )[list(CRITERIA)]
    ks = measured.pivot_table(
        index=["dataset", "model"], columns="criterion", values="K", sort=False
    )[list(CRITERIA)]
    cells = wide.copy().astype(object)
    for column in CRITERIA:
        pairs = zip(ks[column], wide[column], strict=True)
        cells[column] = [f"{k:.0f} / {a:.3f}" for k, a in pairs]
    extra = measured.groupby(["dataset", "model"], sort=False)[
        ["true K", "AP at K", "best at K", "best at K by", "best on the sweep"]
    ].first()
    cells = extra.join(cells).reset_index()
    consensus = table[table["model"] == "consensus partition"][["dataset", "true K", "K", "ARI"]]
    verdict = label_free_rule(measured) if len(table["dataset"].unique()) == len(DATASETS) else None
    notes = [
        f"One run of `benchmarks/label_free.py` ({time.perf_counter() - started:.0f} s here, "
        "2-core machine); each cell is K / ARI of AP at the criterion's preference. Criteria: "
        "motion/ap/label_free.py. `<model>²`: minus the squared Euclidean distance of the same "
        "features. 'best on the sweep' is the best partition the sweep holds, chosen with the "
        "labels (an upper bound for any criterion that picks a sweep point).",
    ]
    rows = ["## Every model x criterion x data set (K / ARI)", "", *markdown(cells), ""]
    rows += ["## The consensus partition itself (evidence accumulation)", ""]
    rows += [*markdown(consensus), ""]
    if verdict is not None:
        headline = label_free_headline(measured, verdict)
        rows += [
            "## Rule 1: each model's default criterion",
            "",
            f"Qualifies: on no set more than {LOSS} below the median; chosen: the qualifying "
            "criterion with the smallest mean shortfall against the best ARI at the true K.",
            "",
            *markdown(verdict),
            "",
            "## Rule 2: the headline",
            "",
            "(ARI at the model's default + AP at the true K) / 2 per set; qualifies: never more "
            f"than {HEADLINE_MARGIN} below dmp.",
            "",
            *markdown(headline),
        ]
    write_results(RESULTS, "Label-free number of groups: every model x criterion", notes, rows)


if __name__ == "__main__":
    main()

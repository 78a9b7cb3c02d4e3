"""Benchmark: the HMM (or the fused) branch's AP on candidate pairs against its dense AP, at the
pipeline's own preference (issue 52: the measurement a size rule for the HMM distances needs,
and the fused branch's at scale).

For the scale data set (``python -m motion.data.blocks``, 4 motion types) at each
``--segments``: the models the pipeline's ``<model>_models`` fit (``--model fused``: every
component's, then the fusion of their similarities with the data set's fused settings); then
``ap_<model>``'s policy (:func:`motion.ap.policy.cluster`, the data set's defaults) on

- the dense similarity (``pairs = "all"``, what the pipeline does at these sizes today: the
  HMM's eq. (4); the fusion of every component's dense similarity),
- the candidate pairs (``pairs = "candidates"``: the distance only for the pairs leveraged AP
  asks for, each segment's neighbours found by the trajectory proxy and NN-descent; the fused:
  every component on its candidate pairs, fused pair by pair).

Each row: seconds for the distances (dense: all n^2; candidate pairs: the random pairs of the
median preference, the rest inside AP's rounds), seconds of AP, clusters, ARI against the
generator's 4 types and, where both ran, against dense AP. ``--skip-dense N`` leaves out the
dense run at N segments (10,008: 365-661 s of distances alone).

    .venv/bin/python benchmarks/hmm_pairs_at_scale.py [--model hmm|fused] [--segments 2400 10008]
        [--skip-dense 10008] [--ts FILE --fps 8]

``--ts``: a UEA ``.ts`` file imported as the data set instead (e.g. all 10,992 PenDigits cases),
dense and candidate pairs both. Writes benchmarks/results/<model>_pairs_at_scale.md (``--ts``:
<model>_pairs_at_scale_<name>.md).

The HMM size rule, stated before the PenDigits run (issue 52, item 1): above
``HMM_CANDIDATE_PAIRS_ABOVE`` (7,500) segments ``hmm_similarity``'s pairs ``auto`` takes
candidate pairs, if on all 10,992 PenDigits cases (the one real set above it) AP on candidate
pairs scores an ARI against the digits no more than 0.05 below AP on the dense similarity. The
scale set has already shown both at 10,008: candidate pairs faster (389 s against 475-770 s of
distances and AP) and nearer the types (0.777 against 0.663). 7,500 is where its measured times
cross: dense grows as n^2 (29 and 115 s at 2,400 and 4,800), candidate pairs about as n^1.2
(81, 161, 389 s at 2,400, 4,800, 10,008); they are equal near 7,300.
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
from candidate_pairs import fitted_models, models_of  # noqa: E402
from common import write_results  # noqa: E402

RESULTS = Path(__file__).parent / "results"


def similarity_of(model_id: str, fitted: dict, segments, pairs: str, defaults: dict):
    """The similarity ``<model_id>_similarity`` computes with ``pairs`` ("all" or "candidates"):
    a matrix or candidate pairs. The fused model's from its components' of the same kind."""
    from motion.models import MODEL_BY_ID
    from motion.similarity.matrices import Similarity

    model = MODEL_BY_ID[model_id]
    if model_id == "fused":
        upstream = {c: similarity_of(c, fitted, segments, pairs, defaults) for c in model.uses}
        fit, compare = model.resolve(defaults)
        models = model.fit(segments, fit, (), None, upstream)
    else:
        models, compare = fitted[model_id]
    if pairs == "all":
        matrix = model.similarity(models, segments, compare).matrix
    else:
        matrix = model.candidate_pairs(models, segments, compare)
    return Similarity(model_id, matrix, segments, None, (), compare=compare)


def measure(model_id: str, n_segments: int, dense: bool, ts: Path | None = None, fps=30.0):
    """The rows of one size (``ts``: of that UEA file imported instead, at ``fps``): dense
    (when asked) and candidate pairs."""
    from sklearn.metrics import adjusted_rand_score
    from upath import UPath

    from motion.ap.engine import AffinityPropagationWarning
    from motion.ap.policy import cluster
    from motion.data.segmentation import true_labels
    from motion.importers.uea import main as import_ts
    from motion.models import MODEL_BY_ID
    from motion.settings import APSettings
    from resources.stored_values import load_value

    fitted_ids = list(MODEL_BY_ID[model_id].uses) or [model_id]
    rows, labels = [], {}
    with tempfile.TemporaryDirectory(prefix=f"motion-{model_id}-pairs-") as folder:
        start = time.perf_counter()
        if ts is None:
            segments, fitted = fitted_models(n_segments, fitted_ids, Path(folder))
            name = f"blocks_x{n_segments // 24}"
        else:
            name = ts.stem.lower()
            imported = import_ts([str(Path(folder) / "data" / name), str(ts), "--fps", str(fps)])
            assert imported == 0, f"importing {ts} failed"
            segments, fitted = models_of(Path(folder), name, fitted_ids)
            n_segments = len(segments)
        fit_seconds = time.perf_counter() - start
        defaults = load_value(UPath(Path(folder) / "storage" / "capture" / name)).defaults
        truth = true_labels(segments)
        ap = APSettings.resolve(defaults, model_id)  # the model's own preference
        for pairs in ("all", "candidates") if dense else ("candidates",):
            start = time.perf_counter()
            similarity = similarity_of(model_id, fitted, segments, pairs, defaults)
            if pairs == "candidates":
                similarity.matrix.random_pairs(20_000, seed=0)  # the median preference's sample
            distance_seconds = time.perf_counter() - start
            start = time.perf_counter()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", AffinityPropagationWarning)
                outcome = cluster(similarity, ap, step=f"ap_{model_id}")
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
    parser.add_argument("--model", choices=["hmm", "fused"], default="hmm")
    parser.add_argument("--segments", type=int, nargs="+", default=[2400, 10008])
    parser.add_argument("--skip-dense", type=int, nargs="*", default=[10008])
    parser.add_argument("--ts", type=Path, help="a UEA .ts file instead of the scale data set")
    parser.add_argument("--fps", type=float, default=30.0, help="frame rate of --ts")
    args = parser.parse_args()
    rows = []
    if args.ts is not None:
        rows += measure(args.model, 0, True, args.ts, args.fps)
    for n in [] if args.ts is not None else args.segments:
        rows += measure(args.model, n, n not in args.skip_dense)
    fits = "HMM fits s" if args.model == "hmm" else "component fits s"
    table = [
        f"| segments | pairs | {fits} | distances s | AP s | how | clusters | ARI vs truth "
        "| ARI vs dense AP |",
        "|---:|---|---:|---:|---:|---|---:|---:|---:|",
    ]
    for r in rows:
        table.append(
            f"| {r['segments']:,} | {r['pairs']} | {r['fit_s']:.0f} | {r['distance_s']:.0f} "
            f"| {r['ap_s']:.0f} | {r['how']} | {r['clusters']} | {r['ari_vs_truth']:.3f} "
            f"| {r['ari_vs_dense']:.3f} |"
        )
    if args.ts is not None:
        command = f"--ts {args.ts} --fps {args.fps:g}"
    else:
        command = "--segments " + " ".join(map(str, args.segments))
        command += f" --skip-dense {' '.join(map(str, args.skip_dense))}" if args.skip_dense else ""
    notes = [
        f"`python benchmarks/hmm_pairs_at_scale.py --model {args.model} {command}"
        + "` (one run, this project's 2-core machine, nothing else running). `how`: the engine "
        "motion.ap.policy ran (dense, leveraged). Distances of candidate pairs: the "
        "median preference's random pairs before AP; the pairs AP's rounds ask for are in AP's "
        "seconds.",
    ]
    branch = "HMM" if args.model == "hmm" else "fused"
    title = f"The {branch} branch on candidate pairs at the pipeline's preference"
    of = "" if args.ts is None else f"_{args.ts.stem.lower()}"
    write_results(RESULTS / f"{args.model}_pairs_at_scale{of}.md", title, notes, table)


if __name__ == "__main__":
    main()

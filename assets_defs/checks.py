"""Asset checks on the data: visible in the UI beside each asset, and blocking downstream
assets where a failure makes their results meaningless (blocking=True: the downstream steps of
the same run are skipped). Each check is partitioned like its asset: it checks the data set of
the run (without ``partitions_def`` a check loads every partition of its asset)."""

import warnings

import dagster as dg
import numpy as np

from assets_defs.partitions import datasets
from motion.data.capture import Dataset, duplicate_recordings, names
from motion.data.segmentation import Segmentation
from motion.models import MODEL_IDS, MOTION_MODELS, MotionModel
from motion.settings import RESEARCH_SAMPLE, RESEARCH_SEED, CaptureSettings
from motion.similarity.matrices import Similarity, identical_pairs, research_sample
from reports.clustering_runs import ClusteringRun

# Partitioned checks are a Dagster preview feature; they are what makes a check load only its
# run's data set, so the preview notice is silenced here (once per import) and nowhere else.
warnings.filterwarnings(
    "ignore", message="Specifying a partitions_def on an AssetCheckSpec", category=dg.PreviewWarning
)


@dg.asset_check(
    asset="capture",
    partitions_def=datasets,
    description="no recording repeats another one frame for frame (warning: duplicates tie "
    "AP's exemplar choice and weigh twice in every clustering)",
)
def recordings_are_distinct(capture: Dataset) -> dg.AssetCheckResult:
    groups = duplicate_recordings(capture)
    return dg.AssetCheckResult(
        passed=not groups,
        severity=dg.AssetCheckSeverity.WARN,
        metadata={
            "duplicates": sum(len(group) - 1 for group in groups),
            "identical_groups": "; ".join(", ".join(group) for group in groups) or "none",
        },
    )


def frames_needed(dataset: Dataset) -> tuple[int, str]:
    """The fewest frames every recording of ``dataset`` must have, and why: its ``min_frames``
    setting (``dataset.toml`` ``[defaults]``, else the library default) or, where more, the
    frames a registered model's fit takes."""
    setting = CaptureSettings.resolve(dataset.defaults).min_frames
    needing = max(MOTION_MODELS, key=lambda m: m.min_frames)
    if needing.min_frames > setting:
        return needing.min_frames, f"the {needing.id} model's fit needs {needing.min_frames}"
    where = "dataset.toml" if "min_frames" in dataset.defaults else "the library default"
    why = CaptureSettings.field_info("min_frames").metadata["description"]
    return setting, f"min_frames = {setting} ({where}: {why})"


def short_recordings_text(dataset: Dataset) -> str | None:
    """One line naming the recordings with too few frames and the minimum with its reason;
    None when every recording has enough."""
    needed, reason = frames_needed(dataset)
    short = [r for r in dataset.recordings if r.n_frames < needed]
    if not short:
        return None
    listed = names([f"{r.recording_id} ({r.n_frames})" for r in short])
    return (
        f"{len(short)} of {len(dataset.recordings)} recordings of {dataset.name} have fewer "
        f"than {needed} frames: {listed}; the minimum is {reason}"
    )


@dg.asset_check(
    asset="capture",
    blocking=True,
    partitions_def=datasets,
    description="every recording has the frames the data set's min_frames setting and the "
    "models' fits need",
)
def recordings_have_enough_frames(capture: Dataset) -> dg.AssetCheckResult:
    needed, reason = frames_needed(capture)
    problem = short_recordings_text(capture)
    return dg.AssetCheckResult(
        passed=problem is None,
        description=problem,
        metadata={
            "shortest": min(r.n_frames for r in capture.recordings),
            "minimum": needed,
            "minimum_reason": reason,
            "too_short": problem or "none",
        },
    )


@dg.asset_check(
    asset="segments",
    additional_ins={"capture": dg.AssetIn("capture")},
    partitions_def=datasets,
    description="at least one segment in every recording (warning: such recordings are skipped)",
)
def segments_found_per_recording(segments: Segmentation, capture: Dataset) -> dg.AssetCheckResult:
    found = {s.recording_id for s in segments}
    without = [r.recording_id for r in capture.recordings if r.recording_id not in found]
    return dg.AssetCheckResult(
        passed=not without,
        severity=dg.AssetCheckSeverity.WARN,
        metadata={
            "segments": len(segments),
            "recordings_without_segments": ", ".join(without) or "none",
        },
    )


def fits_as_configured_check(model: MotionModel) -> dg.AssetChecksDefinition:
    """For a model whose fits can fall back (an HMM with fewer states when Baum-Welch
    collapses): every fit is as configured (warning)."""

    @dg.asset_check(
        asset=f"{model.id}_models",
        name=f"{model.id}_fits_are_as_configured",
        additional_ins={"segments": dg.AssetIn("segments")},
        partitions_def=datasets,
        description="every fit has the configured settings (warning: a fit that could not be "
        "made so was replaced by a fallback, e.g. an HMM with fewer states)",
    )
    def check(models, segments: Segmentation) -> dg.AssetCheckResult:
        fallbacks = model.fit_warnings(models, segments)
        return dg.AssetCheckResult(
            passed=not fallbacks,
            severity=dg.AssetCheckSeverity.WARN,
            metadata={
                "fallback_fits": len(fallbacks),
                "segments": "; ".join(f"{k}: {v}" for k, v in fallbacks.items()) or "none",
            },
        )

    return check


def research_sample_indices(n: int) -> np.ndarray:
    """The segments a check of candidate pairs reads: the research sample, or all n."""
    sample = research_sample(n, RESEARCH_SAMPLE, RESEARCH_SEED)
    return np.arange(n) if sample is None else sample


def checked_matrix(similarity: Similarity) -> tuple[np.ndarray, list[str], dict]:
    """The dense S a check reads, the ids of its segments and the metadata saying what it is:
    S itself, or for candidate pairs the dense S of the research sample (every pair
    computed)."""
    if similarity.dense:
        return similarity.matrix, similarity.segment_ids, {}
    indices = research_sample_indices(len(similarity))
    sample = similarity.subset(indices)
    note = f"candidate pairs: checked on {len(indices)} of {len(similarity)} segments"
    return sample.matrix, sample.segment_ids, {"checked_on": note}


def similarity_check(model: str) -> dg.AssetChecksDefinition:
    @dg.asset_check(
        asset=f"{model}_similarity",
        name=f"{model}_similarity_is_symmetric_and_finite",
        blocking=True,
        partitions_def=datasets,
        description="S is square, symmetric and finite (off the diagonal)",
    )
    def check(similarity: Similarity) -> dg.AssetCheckResult:
        S, _, sampled = checked_matrix(similarity)
        off = S[~np.eye(len(S), dtype=bool)]
        finite = bool(np.isfinite(off).all())
        symmetric = bool(S.shape[0] == S.shape[1] and np.allclose(S, S.T, equal_nan=True))
        return dg.AssetCheckResult(
            passed=finite and symmetric,
            metadata={
                "finite": finite,
                "symmetric": symmetric,
                "max_asymmetry": float(np.nanmax(np.abs(S - S.T))) if S.size else 0.0,
                **sampled,
            },
        )

    return check


def identical_segments_check(model: str) -> dg.AssetChecksDefinition:
    @dg.asset_check(
        asset=f"{model}_similarity",
        name=f"{model}_similarity_has_no_identical_segments",
        partitions_def=datasets,
        description="no two segments at distance 0 (warning: AP gives such twins identical "
        "messages; the exemplar refinement keeps the first in segment order)",
    )
    def check(similarity: Similarity) -> dg.AssetCheckResult:
        S, ids, sampled = checked_matrix(similarity)
        pairs = identical_pairs(S)
        return dg.AssetCheckResult(
            passed=not pairs,
            severity=dg.AssetCheckSeverity.WARN,
            metadata={
                "identical_pairs": len(pairs),
                "first_pairs": ", ".join(f"{ids[i]}={ids[j]}" for i, j in pairs[:20]) or "none",
                **sampled,
            },
        )

    return check


def ap_converged_check(model: str) -> dg.AssetChecksDefinition:
    @dg.asset_check(
        asset=f"ap_{model}",
        name=f"ap_{model}_converged",
        partitions_def=datasets,
        description="AP stopped because its exemplars were stable, not at max_iter (warning)",
    )
    def check(run: ClusteringRun) -> dg.AssetCheckResult:
        return dg.AssetCheckResult(
            passed=bool(run.converged),
            severity=dg.AssetCheckSeverity.WARN,
            metadata={"iterations": run.n_iter or 0, "n_clusters": run.n_clusters},
        )

    return check


CHECKS = [
    recordings_are_distinct,
    recordings_have_enough_frames,
    segments_found_per_recording,
    *(fits_as_configured_check(m) for m in MOTION_MODELS if m.fit_warnings is not None),
    *(similarity_check(model) for model in MODEL_IDS),
    *(identical_segments_check(model) for model in MODEL_IDS),
    *(ap_converged_check(model) for model in MODEL_IDS),
]

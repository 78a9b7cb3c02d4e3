"""hmm_models and hmm_similarity: one Gaussian HMM per segment, and minus the paper's
symmetrised HMM distance (eq. 4) between them."""

import time

import dagster as dg
import numpy as np

from assets_defs.config import HMMConfig, HMMDistanceConfig
from motion.capture import Dataset
from motion.hmm import HMM, scale_distances
from motion.models import MODEL_BY_ID, hmm_unscaled_distances
from motion.segmentation import Segmentation
from motion.settings import HMMDistanceSettings, HMMSettings
from motion.similarity import Similarity
from pipelines.partitions import datasets


@dg.asset(partitions_def=datasets, group_name="hmm")
def hmm_models(
    context: dg.AssetExecutionContext,
    config: HMMConfig,
    capture: Dataset,
    segments: Segmentation,
) -> list[HMM]:
    """A diagonal Gaussian HMM per segment, on values standardised per channel over the data
    set. Non-converged and degenerate fits are kept and listed in the metadata; a segment whose
    Baum-Welch fit collapses with ``n_states`` gets a fallback fit with fewer states (named in
    the metadata, the check ``hmm_fits_have_the_configured_states`` and the report)."""
    settings = config.settings(HMMSettings, capture, "hmm")
    n_states = settings.n_states
    start = time.perf_counter()
    models = MODEL_BY_ID["hmm"].fit(segments, settings, capture.channels, context.log.info)
    seconds = time.perf_counter() - start
    not_converged = [s.segment_id for s, m in zip(segments, models, strict=True) if not m.converged]
    flagged = {
        s.segment_id: list(m.warnings) for s, m in zip(segments, models, strict=True) if m.warnings
    }
    fallbacks = {
        s.segment_id: f"{m.n_states} states (collapsed with {list(m.collapsed_states)})"
        for s, m in zip(segments, models, strict=True)
        if m.collapsed_states
    }
    if fallbacks:
        context.log.warning(
            f"{len(fallbacks)} segment(s) fitted with fewer than {n_states} states because "
            f"Baum-Welch collapsed: {dict(list(fallbacks.items())[:10])}"
        )
    if flagged:
        context.log.warning(f"{len(flagged)} HMM fit(s) with warnings; see the metadata")
    context.add_output_metadata(
        {
            "models": len(models),
            "n_states": n_states,
            "seconds": round(seconds, 2),
            "converged": len(models) - len(not_converged),
            "not_converged": dg.MetadataValue.json(not_converged),
            "iterations_median": float(np.median([m.iterations for m in models])),
            "warnings": dg.MetadataValue.json(flagged),
            "fallback_fits": dg.MetadataValue.json(fallbacks),
        }
    )
    return models


@dg.asset(partitions_def=datasets, group_name="hmm")
def hmm_similarity(
    context: dg.AssetExecutionContext,
    config: HMMDistanceConfig,
    capture: Dataset,
    segments: Segmentation,
    hmm_models: list[HMM],
) -> Similarity:
    """S (n, n) = -D, D the symmetrised Monte-Carlo HMM distance (batched forward algorithm),
    with the segments and every setting that shaped S (no feature vectors: Ward and K-means do
    not apply)."""
    settings = config.settings(HMMDistanceSettings, capture, "hmm")
    start = time.perf_counter()
    # the unscaled distances too, kept for experiments_hmm's other scalings (eq. (4) as it is)
    unscaled = hmm_unscaled_distances(hmm_models, segments, settings, context.log.info)
    S = -scale_distances(unscaled, settings.scaling)
    seconds = time.perf_counter() - start
    context.log.info(f"{len(hmm_models)}^2 HMM distances in {seconds:.1f} s")
    off_diagonal = -S[~np.eye(len(S), dtype=bool)]  # the distances
    context.add_output_metadata(
        {
            "n": len(S),
            "seconds": round(seconds, 3),
            "distance_median": round(float(np.median(off_diagonal)), 4),
            "distance_mean": round(float(off_diagonal.mean()), 4),
            "negative_distances": int((off_diagonal < 0).sum()),
            **settings.params(),
        }
    )
    return Similarity(
        model="hmm",
        matrix=S,
        segments=segments,
        features=None,
        channels=capture.channels,
        settings={
            **segments.fit_settings(),
            **hmm_models[0].fit_settings(),
            **settings.params(),
        },
        defaults=capture.defaults,
        unscaled_distances=unscaled,
    )

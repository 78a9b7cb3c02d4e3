"""hmm_models and hmm_similarity: one Gaussian HMM per segment, and minus the paper's
symmetrised HMM distance (eq. 4) between them."""

import time

import dagster as dg
import numpy as np
from pydantic import Field

from motion.capture import Dataset
from motion.hmm import HMM, Standardiser, distance_matrix, draw_samples, fit_hmm, score_samples
from motion.segmentation import Segmentation
from motion.similarity import Similarity
from pipelines.config import resolve
from pipelines.partitions import datasets


class HMMConfig(dg.Config):
    n_states: int | None = Field(default=None, ge=1, description="hidden states; None = default, 5")
    n_iter: int = Field(default=100, ge=1, description="Baum-Welch iterations at most")
    tol: float = Field(
        default=1e-2, gt=0, description="log-likelihood gain that counts as converged"
    )
    min_covar: float = Field(default=1e-3, gt=0, description="variance floor (standardised units)")
    seed: int = 0


class HMMDistanceConfig(dg.Config):
    n_samples: int = Field(default=1, ge=1, description="sequences sampled per model")
    sample_length: int = Field(
        default=0, ge=0, description="frames per sequence; 0 = the segment's"
    )
    seed: int = 0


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
    n_states = int(resolve(config.n_states, capture, "n_states", 5, "hmm"))
    standardise = Standardiser.fit([s.values for s in segments])
    models = []
    start = time.perf_counter()
    for number, segment in enumerate(segments):
        try:
            model = fit_hmm(
                standardise(segment.values),
                n_states=n_states,
                n_iter=config.n_iter,
                tol=config.tol,
                min_covar=config.min_covar,
                seed=config.seed,
            )
        except ValueError as error:
            raise ValueError(f"segment {segment.segment_id}: {error}") from error
        models.append(model)
        if (number + 1) % 50 == 0 or number + 1 == len(segments):
            context.log.info(f"fitted {number + 1} of {len(segments)} HMMs")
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
    lengths = [config.sample_length or s.n_frames for s in segments]
    start = time.perf_counter()
    samples = draw_samples(hmm_models, lengths, config.n_samples, config.seed)
    context.log.info(f"sampled {config.n_samples} sequence(s) per model; scoring them")
    material = score_samples(hmm_models, samples, progress=context.log.info)
    distances = distance_matrix(material, len(hmm_models))
    seconds = time.perf_counter() - start
    context.log.info(f"{len(hmm_models)}^2 HMM distances in {seconds:.1f} s")
    off_diagonal = distances[~np.eye(len(distances), dtype=bool)]
    context.add_output_metadata(
        {
            "n": len(distances),
            "seconds": round(seconds, 3),
            "distance_median": round(float(np.median(off_diagonal)), 4),
            "distance_mean": round(float(off_diagonal.mean()), 4),
            "negative_distances": int((off_diagonal < 0).sum()),
            "n_samples": config.n_samples,
        }
    )
    return Similarity(
        model="hmm",
        matrix=-distances,
        segments=segments,
        features=None,
        channels=capture.channels,
        settings={
            **segments.fit_settings(),
            # "seed" alone would collide with the seed of K-medoids and the subset check
            **{
                ("hmm_seed" if k == "seed" else k): v
                for k, v in hmm_models[0].fit_settings().items()
            },
            "n_samples": config.n_samples,
            "sample_length": config.sample_length,
            "distance_seed": config.seed,
        },
        defaults=capture.defaults,
    )

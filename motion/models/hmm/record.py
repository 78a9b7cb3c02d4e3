"""Model ``hmm``: a diagonal Gaussian HMM per segment (:mod:`motion.models.hmm.gaussian_hmm`) on
channels standardised over the data set; similarity minus the symmetrised Monte-Carlo distance of
eq. (4) after the configured scaling; the experiments add the other scalings.

The library's distance (recognition) is the paper's symmetrised eq. (4), in nats per frame,
between the HMM fitted to the new segment O and the exemplar's: the mean of
``(1/T) [log P(O | own) - log P(O | exemplar)]`` (O itself in place of a sample of the own
HMM) and ``(1/T') [log P(O' | exemplar) - log P(O' | own)]`` for O' a sample of the exemplar
HMM (its own length, seeded by the cluster number, so the same every time). The second half is
what stops a broad exemplar HMM, which explains any O fairly well, from attracting everything
(measured on NATOPS: HMM library accuracy 0.16 one-sided, 0.37 symmetrised).
"""

from __future__ import annotations

import os
import time
from collections.abc import Sequence

import numpy as np

from motion.data.segmentation import Segment
from motion.data.standardise import Standardiser
from motion.models._base import (
    ExperimentVariant,
    MotionModel,
    Progress,
    Recognition,
    Similarities,
)
from motion.models.hmm.distance import (
    HMMPairDistances,
    hmm_distances,
    scale_distances,
)
from motion.models.hmm.gaussian_hmm import HMM, fit_hmm, log_likelihoods
from motion.models.hmm.gaussian_hmm import sample as sample_hmm
from motion.settings import (
    HMM_SCALINGS,
    SELF_TUNING_NEIGHBOUR,
    HMMDistanceSettings,
    HMMSettings,
)
from motion.similarity.candidate_pairs import CandidatePairs, local_scales, trajectory_proxy
from motion.similarity.pair_distances import RunnerPairs
from motion.similarity.parallel import BlockRunner

EXEMPLAR_SAMPLE_SEED = 0  # + the cluster number: the exemplar HMM samples of the HMM distance


# At least this many segments: the fits run in fit_workers() processes (joblib), in chunks of
# FIT_CHUNK. Each fit is one process's work (hmmlearn's Baum-Welch), so in the one-step-at-a-time
# run the other core sat idle (hmm_models at 10,008 blocks segments: 315 s). Below it a worker
# pool's start (about a second) costs more than it saves; every shared data set (at most 360
# segments) lies below it.
PARALLEL_FITS_FROM = 1_000
FIT_CHUNK = 100
# Above this many segments hmm_similarity's pairs "auto" takes candidate pairs (the eq. (4)
# distance only for the pairs the clusterings ask for) although the dense n^2 would fit the
# memory budget: by the rule of benchmarks/hmm_pairs_at_scale.py, stated before PenDigits was
# measured. On the scale set the dense path grows as n^2 (29, 115 s at 2,400, 4,800 segments,
# 475-770 s at 10,008) and candidate pairs about as n^1.2 (81, 161, 389 s), equal near 7,300;
# at 10,008 candidate pairs also found the types better (ARI 0.777 against 0.663), and on all
# 10,992 PenDigits cases they scored 0.077 against dense's 0.082 (within the rule's 0.05) in
# 168 s against 307 s (benchmarks/results/hmm_pairs_at_scale*.md). Every shared data set as
# `make run` and the label-free benchmark read them lies below it.
CANDIDATE_PAIRS_ABOVE = 7_500


def fit_workers() -> int:
    """Processes for the HMM fits: the threads a step may use (``NUMBA_NUM_THREADS``, which the
    pipeline's executor sets to cores per concurrent step), at most the machine's cores."""
    import numba

    return max(1, min(numba.config.NUMBA_NUM_THREADS, os.cpu_count() or 1))


def fit_hmms(
    segments: Sequence[Segment],
    settings: HMMSettings,
    channels=(),
    progress: Progress = None,
    upstream=None,
    workers: int | None = None,
) -> list[HMM]:
    """A diagonal Gaussian HMM per segment, on values standardised per channel over all the
    segments; a fit that cannot be made names its segment. ``workers``: processes for the fits
    (None: :func:`fit_workers` from PARALLEL_FITS_FROM segments on, else this one); each fit
    depends only on its segment and the settings, so the models are the same either way."""
    standardise = Standardiser.fit([s.values for s in segments])
    options = settings.fit_options()
    if workers is None:
        workers = fit_workers() if len(segments) >= PARALLEL_FITS_FROM else 1
    chunks = [
        ([s.segment_id for s in part], [standardise(s.values) for s in part])
        for part in (segments[i : i + FIT_CHUNK] for i in range(0, len(segments), FIT_CHUNK))
    ]
    if workers > 1:
        from joblib import Parallel, delayed

        fitted = Parallel(n_jobs=workers, return_as="generator")(
            delayed(_fit_chunk)(ids, values, options) for ids, values in chunks
        )
    else:
        fitted = (_fit_chunk(ids, values, options) for ids, values in chunks)
    models: list[HMM] = []
    for chunk_models in fitted:
        models.extend(chunk_models)
        if progress is not None:
            progress(f"fitted {len(models)} of {len(segments)} HMMs")
    return models


def _fit_chunk(ids: list[str], values: list[np.ndarray], options: dict) -> list[HMM]:
    models = []
    for segment_id, segment_values in zip(ids, values, strict=True):
        try:
            models.append(fit_hmm(segment_values, **options))
        except ValueError as error:
            raise ValueError(f"segment {segment_id}: {error}") from error
    return models


def hmm_unscaled_distances(
    models: list[HMM],
    segments,
    settings: HMMDistanceSettings,
    progress: Progress = None,
    runner: BlockRunner | None = None,
) -> np.ndarray:
    """The symmetrised Monte-Carlo distances of eq. (4) (n, n) between ``models`` of
    ``segments`` (their lengths set the samples'), before any scaling; scored in blocks by
    ``runner`` where given (:mod:`motion.similarity.parallel`)."""
    return hmm_distances(
        models,
        [s.n_frames for s in segments],
        settings.n_samples,
        settings.distance_seed,
        sample_length=settings.sample_length,
        progress=progress,
        runner=runner,
    )


def hmm_similarity(
    models: list[HMM],
    segments,
    settings: HMMDistanceSettings,
    progress: Progress = None,
    runner: BlockRunner | None = None,
) -> Similarities:
    """S: minus the symmetrised Monte-Carlo distance of eq. (4) after ``settings.scaling``
    (:func:`motion.models.hmm.distance.scale_distances`); no feature vectors; the unscaled distances
    beside. ``runner``: where the blocks of the distances' scoring run (default: here)."""
    start = time.perf_counter()
    unscaled = hmm_unscaled_distances(models, segments, settings, progress, runner)
    if progress is not None:
        progress(f"{len(models)}^2 HMM distances in {time.perf_counter() - start:.1f} s")
    return Similarities(-scale_distances(unscaled, settings.scaling), None, unscaled)


def hmm_candidate_pairs(
    models: list[HMM],
    segments,
    settings: HMMDistanceSettings,
    progress: Progress = None,
    runner: BlockRunner | None = None,
) -> CandidatePairs:
    """The same similarity as :func:`hmm_similarity` (the same sampled sequences), computed
    only for the pairs asked for (:mod:`motion.similarity.candidate_pairs`); the self-tuning scales
    from each segment's nearest by the HMM distance, searched from the trajectory proxy's nearest,
    their distances computed by ``runner`` where given (:class:`RunnerPairs`)."""
    start = time.perf_counter()
    pairs = HMMPairDistances(
        models,
        [s.n_frames for s in segments],
        settings.n_samples,
        settings.distance_seed,
        sample_length=settings.sample_length,
    )
    proxy = trajectory_proxy(segments)
    scales = None
    if settings.scaling == "self-tuning":
        searched = pairs if runner is None else RunnerPairs(pairs, runner)
        scales = local_scales(searched, proxy, SELF_TUNING_NEIGHBOUR)
    if progress is not None:
        progress(
            f"{len(models)} HMMs sampled and scored for candidate pairs"
            + (
                " (the self-tuning scales among each one's proxy neighbours)"
                if scales is not None
                else ""
            )
            + f" in {time.perf_counter() - start:.1f} s"
        )
    return CandidatePairs(pairs, proxy, scales, keep_unscaled=True)


def describe(models: list[HMM], segments) -> dict:
    not_converged = [s.segment_id for s, m in zip(segments, models, strict=True) if not m.converged]
    return {
        "n_states": int(max(m.n_states for m in models)),
        "converged": len(models) - len(not_converged),
        "not_converged": not_converged,
        "iterations_median": float(np.median([m.iterations for m in models])),
        "warnings": {
            s.segment_id: list(m.warnings)
            for s, m in zip(segments, models, strict=True)
            if m.warnings
        },
    }


def fallback_fits(models: list[HMM], segments) -> dict[str, str]:
    """The segments whose Baum-Welch fit collapsed with the configured number of states and
    was replaced by one with fewer."""
    return {
        s.segment_id: f"{m.n_states} states (collapsed with {list(m.collapsed_states)})"
        for s, m in zip(segments, models, strict=True)
        if m.collapsed_states
    }


def variants(segments, similarity, models, defaults, progress: Progress = None):
    """The other scalings of the same sampled distances (the same seeds)."""
    used = similarity.compare.scaling
    found = []
    for scaling in HMM_SCALINGS:
        if scaling == used:
            continue
        start = time.perf_counter()
        unscaled = similarity.unscaled_distances
        if unscaled is None:  # stored before the unscaled distances were kept: sample again
            unscaled = hmm_unscaled_distances(models, segments, similarity.compare)
        found.append(
            ExperimentVariant(
                f"hmm, {scaling}",
                -scale_distances(unscaled, scaling),
                None,
                {"scaling": scaling},
                time.perf_counter() - start,
            )
        )
    return found


# ---------------------------------------------------------------------------------------------
# Recognition


def exemplar_sample(hmm: HMM, cluster: int) -> np.ndarray:
    """The sequence (T, D) drawn from cluster ``cluster``'s exemplar HMM for the symmetrised
    distance: ``hmm.n_frames`` frames, seeded by the cluster number (standardised units)."""
    rng = np.random.default_rng(EXEMPLAR_SAMPLE_SEED + cluster)
    return sample_hmm(hmm, hmm.n_frames, 1, rng)[0]


def own_hmm(settings, values: np.ndarray) -> HMM:
    """The HMM of a new segment (T, C), fitted as the library's settings say."""
    return fit_hmm(settings.standardiser(values), **settings.hmm.fit_options())


def symmetrised_distances(
    standardised: np.ndarray,
    own: HMM,
    exemplar_hmms: Sequence[HMM],
    exemplar_samples: Sequence[np.ndarray],
) -> np.ndarray:
    """(K,) the symmetrised eq. (4) between a sequence's own HMM and each exemplar HMM (see
    the module docstring); ``standardised`` (T, C) the sequence in the HMMs' units."""
    scores = log_likelihoods([own, *exemplar_hmms], standardised[None])[0] / len(standardised)
    forward = scores[0] - scores[1:]
    backward = np.empty(len(exemplar_hmms))
    for k, (hmm, drawn) in enumerate(zip(exemplar_hmms, exemplar_samples, strict=True)):
        on_drawn = log_likelihoods([hmm, own], drawn[None])[0] / len(drawn)
        backward[k] = on_drawn[0] - on_drawn[1]
    return 0.5 * (forward + backward)


def distances(library, segment: Segment, known: dict) -> np.ndarray:
    if "hmm" not in known:
        known["hmm"] = own_hmm(library.settings, segment.values)
    return symmetrised_distances(
        library.settings.standardiser(segment.values),
        known["hmm"],
        [e.hmm for e in library.entries],
        library.exemplar_samples,
    )


MODEL = MotionModel(
    id="hmm",
    description="diagonal Gaussian HMM per segment (motion.models.hmm.gaussian_hmm); similarity: "
    "minus the "
    "symmetrised Monte-Carlo distance of eq. (4)",
    fit_settings=HMMSettings,
    fit=fit_hmms,
    similarity_settings=HMMDistanceSettings,
    similarity=hmm_similarity,
    has_features=False,
    features_tag="hmm",
    recognition=Recognition(lambda settings, segment: None, distances),
    library_uses=("hmm",),
    describe_fit=describe,
    fit_warnings=fallback_fits,
    variants=variants,
    variant_name=lambda fit, compare: f"hmm, {compare.scaling}",
    distributes=True,
    candidate_pairs=hmm_candidate_pairs,
    candidate_pairs_above=CANDIDATE_PAIRS_ABOVE,
)

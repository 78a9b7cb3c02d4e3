"""Model ``dmp``: a Dynamic Movement Primitive per segment (:mod:`motion.models.dmp.primitive`, the
paper's eqs. (1)-(3)); similarity minus the Euclidean distance between the stacked weight vectors;
the experiments add the feature variants of :mod:`motion.research.experiments`."""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np

from motion.data.segmentation import Segment
from motion.models._base import (
    ExperimentVariant,
    MotionModel,
    Progress,
    Similarities,
    euclidean_recognition,
)
from motion.models.dmp.features import FEATURE_VARIANTS, variant_features, variant_fit
from motion.models.dmp.primitive import DMP, MIN_FRAMES, feature_matrix, fit_dmp, reproduction_error
from motion.settings import DMPSettings, DMPSimilaritySettings
from motion.similarity.candidate_pairs import CandidatePairs, euclidean_candidate_pairs
from motion.similarity.matrices import negative_euclidean


def fit_dmps(
    segments: Sequence[Segment],
    settings: DMPSettings,
    channels=(),
    progress: Progress = None,
    upstream=None,
) -> list[DMP]:
    """A DMP (eqs. 1-3) per segment."""
    return [fit_dmp(s.times, s.values, channels=channels, **settings.params()) for s in segments]


def dmp_similarity(
    models: list[DMP], segments, settings: DMPSimilaritySettings, progress: Progress = None
) -> Similarities:
    """S: minus the (squared) Euclidean distance between the weight vectors; the vectors."""
    features = feature_matrix(models)
    return Similarities(negative_euclidean(features, squared=settings.squared), features)


def dmp_candidate_pairs(
    models: list[DMP], segments, settings: DMPSimilaritySettings, progress: Progress = None
) -> CandidatePairs:
    """The same similarity as :func:`dmp_similarity`, computed only for the pairs asked for
    (:mod:`motion.similarity.candidate_pairs`); the weight vectors are their own proxy."""
    return euclidean_candidate_pairs(feature_matrix(models), squared=settings.squared)


def describe(models: list[DMP], segments) -> dict:
    errors = [reproduction_error(m, s.values) for m, s in zip(models, segments, strict=True)]
    return {
        "features_per_model": int(models[0].feature_vector.size),
        "reproduction_error_max": round(max(errors), 5),
        "reproduction_error_median": round(float(np.median(errors)), 5),
    }


def variants(segments, similarity, models, defaults, progress: Progress = None):
    """Every feature variant of :data:`motion.models.dmp.features.FEATURE_VARIANTS` but the paper's
    (which is the configured similarity itself), each fitted like the configured DMPs but in
    the variant's own field."""
    configured = DMPSettings(**models[0].fit_settings())
    found = []
    for number, variant in enumerate(FEATURE_VARIANTS[1:], start=2):
        if progress is not None:
            progress(f"feature variant {number}/{len(FEATURE_VARIANTS)}: {variant.name}")
        start = time.perf_counter()
        features = variant_features(list(segments), variant, configured)
        fit = variant_fit(variant, configured)
        found.append(
            ExperimentVariant(
                variant.name,
                negative_euclidean(features),
                features,
                {"n_basis": fit.n_basis, "ridge": fit.ridge, "canonical": fit.canonical},
                time.perf_counter() - start,
            )
        )
    return found


def represent(settings, segment: Segment) -> np.ndarray:
    """The clustering DMP weights of a segment, as the library's settings fit them."""
    return fit_dmp(
        segment.times,
        segment.values,
        n_basis=settings.dmp.n_basis,
        ridge=settings.dmp.ridge,
        canonical=settings.dmp.canonical,
    ).feature_vector


MODEL = MotionModel(
    id="dmp",
    description="Dynamic Movement Primitive per segment (motion.models.dmp.primitive); similarity: "
    "minus the "
    "Euclidean distance between the weight vectors",
    fit_settings=DMPSettings,
    fit=fit_dmps,
    similarity_settings=DMPSimilaritySettings,
    similarity=dmp_similarity,
    has_features=True,
    features_tag="paper",
    recognition=euclidean_recognition(
        "dmp", represent, lambda settings: (len(settings.channels) * settings.dmp.n_basis,)
    ),
    describe_fit=describe,
    variants=variants,
    candidate_pairs=dmp_candidate_pairs,
    min_frames=MIN_FRAMES,
)

"""dmp_models and dmp_similarity: one DMP per segment, and the paper's similarity between them."""

import dagster as dg
import numpy as np

from assets_defs.config import DMPConfig, DMPSimilarityConfig
from motion.capture import Dataset
from motion.dmp import DMP, reproduction_error
from motion.models import MODEL_BY_ID
from motion.segmentation import Segmentation
from motion.settings import DMPSettings, DMPSimilaritySettings
from motion.similarity import Similarity
from pipelines.partitions import datasets


@dg.asset(partitions_def=datasets, group_name="dmp")
def dmp_models(
    context: dg.AssetExecutionContext,
    config: DMPConfig,
    capture: Dataset,
    segments: Segmentation,
) -> list[DMP]:
    """A DMP (eqs. 1-3) per segment; its stacked weights are the segment's feature vector."""
    settings = config.settings(DMPSettings, capture, "dmp")
    models = MODEL_BY_ID["dmp"].fit(segments, settings, capture.channels)
    errors = [reproduction_error(m, s.values) for m, s in zip(models, segments, strict=True)]
    context.add_output_metadata(
        {
            "models": len(models),
            **settings.params(),
            "features_per_model": int(models[0].feature_vector.size),
            "reproduction_error_max": round(max(errors), 5),
            "reproduction_error_median": round(float(np.median(errors)), 5),
        }
    )
    return models


@dg.asset(partitions_def=datasets, group_name="dmp")
def dmp_similarity(
    context: dg.AssetExecutionContext,
    config: DMPSimilarityConfig,
    capture: Dataset,
    segments: Segmentation,
    dmp_models: list[DMP],
) -> Similarity:
    """S (n, n): negative Euclidean distance between the DMP weight vectors (the paper's), with
    the weight vectors, the segments and every setting that shaped S (what the clusterings
    need)."""
    settings = config.settings(DMPSimilaritySettings, capture, "dmp")
    S, features = MODEL_BY_ID["dmp"].similarity(dmp_models, segments, settings)
    off_diagonal = S[~np.eye(len(S), dtype=bool)]
    context.add_output_metadata(
        {
            "n": len(S),
            "median": round(float(np.median(off_diagonal)), 5),
            "min": round(float(off_diagonal.min()), 5),
            **settings.params(),
        }
    )
    return Similarity(
        model="dmp",
        matrix=S,
        segments=segments,
        features=features,
        channels=capture.channels,
        settings={
            **segments.fit_settings(),
            **dmp_models[0].fit_settings(),
            **settings.params(),
        },
        defaults=capture.defaults,
    )

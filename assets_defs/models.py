"""<id>_models and <id>_similarity for every motion model of the registry (motion.models): the
segments (or, for a model that combines others, their similarities) become models, and the
models the similarity matrix S with what the clusterings need beside it."""

import time

import dagster as dg
import numpy as np

from assets_defs.config import check_memory, model_configs, pairs_choice
from assets_defs.partitions import datasets
from motion.data.capture import Dataset
from motion.data.segmentation import Segmentation
from motion.models import MotionModel, Similarities
from motion.settings import MEDIAN_PAIRS, Settings
from motion.similarity.matrices import Similarity
from motion.similarity.memory import over_budget
from resources.distance_workers import step_distance_runner


def _json_ready(metadata: dict) -> dict:
    """Metadata values Dagster shows: lists and dicts as JSON, the rest as they are."""
    return {
        key: dg.MetadataValue.json(value) if isinstance(value, list | dict) else value
        for key, value in metadata.items()
    }


def models_asset(model: MotionModel) -> dg.AssetsDefinition:
    """The asset ``<id>_models``: ``model.fit`` on the segments with the run's settings."""
    fit_config, _ = model_configs(model)
    ins = {used: dg.AssetIn(f"{used}_similarity") for used in model.uses}

    @dg.asset(
        name=f"{model.id}_models",
        partitions_def=datasets,
        group_name=model.id,
        ins=ins,
        description=f"{model.description}: the fit of every segment.",
    )
    def fit(
        context: dg.AssetExecutionContext,
        config: fit_config,
        capture: Dataset,
        segments: Segmentation,
        **upstream: Similarity,
    ):
        settings = config.settings(model.fit_settings, capture, model.id)
        start = time.perf_counter()
        models = model.fit(segments, settings, capture.channels, context.log.info, upstream)
        seconds = time.perf_counter() - start
        warnings = model.fit_warnings(models, segments) if model.fit_warnings else {}
        if warnings:
            context.log.warning(
                f"{len(warnings)} {model.id} fit(s) not as configured: "
                f"{dict(list(warnings.items())[:10])}"
            )
        context.add_output_metadata(
            _json_ready(
                {
                    "models": len(models),
                    **settings.params(),
                    "seconds": round(seconds, 3),
                    **model.describe_fit(models, segments),
                    **({"fallback_fits": warnings} if model.fit_warnings else {}),
                }
            )
        )
        return models

    return fit


def similarity_asset(model: MotionModel) -> dg.AssetsDefinition:
    """The asset ``<id>_similarity``: S (n, n) from the models, with the segments, the feature
    vectors where the model has them and every setting that shaped S."""
    _, similarity_config = model_configs(model)

    @dg.asset(
        name=f"{model.id}_similarity",
        partitions_def=datasets,
        group_name=model.id,
        ins={"models": dg.AssetIn(f"{model.id}_models")},
        description=f"S (n, n) of the {model.id} model: {model.description}.",
    )
    def similarity(
        context: dg.AssetExecutionContext,
        config: similarity_config,
        capture: Dataset,
        segments: Segmentation,
        models,
    ) -> Similarity:
        settings = config.settings(model.similarity_settings, capture, model.id)
        fit_settings = _fit_settings(
            model, models, config.settings(model.fit_settings, capture, model.id)
        )
        if _candidate_pairs(context, model, pairs_choice(config), len(segments), models):
            found, metadata = _candidate_pair_similarity(
                context, model, config, models, segments, settings
            )
        else:
            check_memory(f"{model.id}_similarity", "similarity", len(segments))
            found, metadata = _dense_similarity(context, model, config, models, segments, settings)
        context.add_output_metadata({**metadata, **settings.params()})
        return Similarity(
            model=model.id,
            matrix=found.matrix,
            segments=segments,
            features=found.features,
            channels=capture.channels,
            fit=fit_settings,
            compare=settings,
            defaults=capture.defaults,
            unscaled_distances=found.unscaled_distances,
        )

    return similarity


def _candidate_pair_similarity(context, model: MotionModel, config, models, segments, settings):
    """The model's candidate pairs (as :class:`Similarities`, the source as the matrix) and
    their metadata, the distances described by random pairs (there is no matrix of all).
    Where the model distributes its distances, those computed here (the HMM's scale search,
    the random pairs) go to the Dask cluster of the config."""
    start = time.perf_counter()
    if model.distributes:
        with step_distance_runner(
            config.scheduler_address, context.log.info, "candidate-pair distances computed"
        ) as runner:
            source = model.candidate_pairs(
                models, segments, settings, context.log.info, runner=runner
            )
            with source.computed_by(runner):
                sampled = -source.random_pairs(MEDIAN_PAIRS, seed=0)
    else:
        source = model.candidate_pairs(models, segments, settings, context.log.info)
        sampled = -source.random_pairs(MEDIAN_PAIRS, seed=0)
    metadata = {
        "n": len(segments),
        "pairs": "candidates",
        "seconds": round(time.perf_counter() - start, 3),
        "distance_median": round(float(np.median(sampled)), 5),
        "distance_max_of_sampled_pairs": round(float(sampled.max()), 5),
        "sampled_pairs": len(sampled),
    }
    return Similarities(source, source.features), metadata


def _dense_similarity(context, model: MotionModel, config, models, segments, settings):
    """The model's dense similarity (:class:`Similarities`), its distances scored by the Dask
    cluster of the config where the model distributes them, and its metadata."""
    start = time.perf_counter()
    if model.distributes:
        with step_distance_runner(
            config.scheduler_address, context.log.info, "distances scored in blocks"
        ) as runner:
            found = model.similarity(models, segments, settings, context.log.info, runner=runner)
    else:
        found = model.similarity(models, segments, settings, context.log.info)
    seconds = time.perf_counter() - start
    S = found.matrix
    distances = -S[~np.eye(len(S), dtype=bool)]
    metadata = {
        "n": len(S),
        "seconds": round(seconds, 3),
        "distance_median": round(float(np.median(distances)), 5),
        "distance_max": round(float(distances.max()), 5),
        # below 0 before the model took them as 0 (HMM: Monte-Carlo noise of eq. (4))
        "negative_distances": negative_distances(found, distances),
    }
    return found, metadata


def negative_distances(found: Similarities, distances: np.ndarray) -> int:
    """How many off-diagonal distances were below 0 before the model's scaling: in its
    unscaled distances (n, n) where it keeps them, else in ``distances`` (the off-diagonal
    -S). Counted in place, without another n x n copy."""
    raw = found.unscaled_distances
    if raw is None:
        return int((distances < 0).sum())
    return int((raw < 0).sum() - (np.diagonal(raw) < 0).sum())


def _candidate_pairs(context, model: MotionModel, choice: str, n: int, models) -> bool:
    """Whether ``model``'s similarity on ``n`` segments computes candidate pairs only: asked
    for (``pairs`` "candidates"), or "auto" and either ``n`` above the model's
    ``candidate_pairs_above``, or the dense similarity over the memory budget, or ``models`` (a
    combination of other models' similarities, such as the fusion) holding candidate pairs
    (logged with the reason). "all", or a model without candidate
    pairs: the dense one (which stops over the budget)."""
    if model.candidate_pairs is None or choice == "all":
        return False
    if choice == "candidates":
        context.log.info(f"{model.id}_similarity: candidate pairs (pairs 'candidates')")
        return True
    above = model.candidate_pairs_above
    if above is not None and n > above:
        context.log.info(
            f"{model.id}_similarity at n = {n:,} segments: candidate pairs (pairs 'auto' above "
            f"{above:,} segments, where they are the faster path)"
        )
        return True
    if not getattr(models, "dense", True):
        pending = ", ".join(f"{c}_similarity" for c in getattr(models, "pending", []))
        context.log.info(
            f"{model.id}_similarity: candidate pairs, as its components' ({pending}) hold"
        )
        return True
    too_big = over_budget(f"{model.id}_similarity", "similarity", n)
    if too_big is not None:
        context.log.info(f"{too_big}: candidate pairs instead, computed as they are asked for")
    return too_big is not None


def _fit_settings(model: MotionModel, models, settings: Settings) -> Settings:
    """The settings the models were fitted with, as they record them (typed, ``model``'s
    ``fit_settings`` class): one object for the data set with its ``settings``, or a list of
    models each with ``fit_settings()`` (a DMP, an HMM); else ``settings``, the data set's."""
    if isinstance(getattr(models, "settings", None), Settings):
        return models.settings
    first = models[0] if isinstance(models, list) and models else None
    recorded = getattr(first, "fit_settings", None)
    return model.fit_settings(**recorded()) if callable(recorded) else settings

"""The Dagster code location: every asset, the MLflow resource, IO and the executor."""

from collections.abc import Sequence

import dagster as dg

from assets_defs.capture import capture
from assets_defs.checks import CHECKS
from assets_defs.clustering import clustering_assets
from assets_defs.comparison import model_agreement, model_consensus
from assets_defs.evaluation import evaluation_asset
from assets_defs.experiments import experiments_asset
from assets_defs.library import generation_asset, motion_library_asset
from assets_defs.models import models_asset, similarity_asset
from assets_defs.partitions import register_at_load
from assets_defs.results import results, results_report
from assets_defs.segments import segments
from assets_defs.subset_check import subset_then_full_asset
from assets_defs.sweeps import preference_sweep_asset
from motion.models import MOTION_MODELS, MotionModel
from pipelines.automation import sensor_and_schedule
from pipelines.executors import executor_from_environment, one_library_thread
from resources.ap_messages import APMessageStore
from resources.mlflow_tracking import MLflowTracking
from resources.model_choice import environment_models
from resources.paths import storage_dir
from resources.stored_values import StoredValues


def model_assets(model: MotionModel) -> list[dg.AssetsDefinition]:
    """What every motion model gets: its models and similarity, AP and the baselines that
    apply, the preference sweep, the subset check, the evaluation table, the experiments, the
    regeneration of its exemplars (by their DMPs) and the exemplar library."""
    return [
        models_asset(model),
        similarity_asset(model),
        *clustering_assets(
            model.id, has_features=model.has_features, distributes=model.distributes
        ),
        preference_sweep_asset(model.id),
        subset_then_full_asset(model.id),
        evaluation_asset(model.id, has_features=model.has_features),
        experiments_asset(model),
        generation_asset(model),
        motion_library_asset(model),
    ]


# model id -> its branch's assets
MODEL_ASSETS = {model.id: model_assets(model) for model in MOTION_MODELS}

ASSETS = [
    capture,
    segments,
    *(asset for assets in MODEL_ASSETS.values() for asset in assets),
    model_agreement,
    model_consensus,
    results,
    results_report,
]

RESOURCES = {
    "mlflow": MLflowTracking(),
    "ap_messages": APMessageStore(),
    "io_manager": StoredValues(base_dir=str(storage_dir())),
}


def asset_selection_for(models: Sequence[str]) -> list[dg.AssetKey] | None:
    """The assets a run of ``models`` (model ids, with the models they use: see
    resources/model_choice.py) materializes: every asset but the other models' branches; None
    when that is every asset."""
    left_out = {
        key for model, assets in MODEL_ASSETS.items() if model not in models
        for asset in assets for key in asset.keys
    }  # fmt: skip
    if not left_out:
        return None
    return [key for asset in ASSETS for key in asset.keys if key not in left_out]


# $MOTION_MODELS (e.g. dmp,hmm) restricts the job to those models' branches wherever the
# definitions load: the CLI's `dagster job execute -j everything`, the UI's launchpad, workers
everything_job = dg.define_asset_job(
    "everything",
    selection=asset_selection_for(environment_models()) or dg.AssetSelection.all(),
)
dataset_sensor, nightly_reprocessing = sensor_and_schedule(everything_job, asset_selection_for)

defs = dg.Definitions(
    assets=ASSETS,
    asset_checks=CHECKS,
    resources=RESOURCES,
    jobs=[everything_job],
    sensors=[dataset_sensor],
    schedules=[nightly_reprocessing],
    # in-process by default; $MOTION_EXECUTOR=multiprocess or dask (pipelines/executors.py)
    executor=executor_from_environment(),
)

register_at_load()
one_library_thread()

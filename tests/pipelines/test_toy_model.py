"""The model registry's promise: a new motion model is one module's worth of code and one
registry entry, and gets its whole branch of assets (models, similarity, AP and every baseline
that applies, sweep, subset check, evaluation, experiments, generation, library) without any
change elsewhere. The recipe of docs/development.md ("Adding a motion model") is what this test
does."""

from collections.abc import Sequence
from dataclasses import dataclass

import dagster as dg
import mlflow
import numpy as np
import pytest

from assets_defs.capture import capture
from assets_defs.segments import segments
from motion.algorithms import baselines_for
from motion.library import load_library, recognize
from motion.models import (
    MODEL_BY_ID,
    MotionModel,
    Similarities,
    euclidean_recognition,
)
from motion.segmentation import Segment
from motion.settings import Settings, setting
from motion.similarity import negative_euclidean
from pipelines.definitions import model_assets
from resources.ap_messages import APMessageStore
from resources.mlflow_tracking import MLflowTracking
from resources.paths import library_dir
from resources.stored_values import StoredValues


@dataclass(frozen=True)
class ToySettings(Settings):
    """The toy model's one setting."""

    toy_scale: float = setting(1.0, "a factor on every mean", gt=0)


def _means(segments: Sequence[Segment], settings: ToySettings) -> np.ndarray:
    return np.stack([settings.toy_scale * s.values.mean(axis=0) for s in segments])


def toy_fit(segments, settings: ToySettings, channels=(), progress=None, upstream=None):
    """A segment becomes the mean of its frames (C,)."""
    return _means(segments, settings)


def toy_similarity(models, segments, settings, progress=None) -> Similarities:
    return Similarities(negative_euclidean(models), np.asarray(models))


TOY = MotionModel(
    id="toy",
    description="the mean frame of a segment",
    fit_settings=ToySettings,
    fit=toy_fit,
    similarity_settings=ToySettings,
    similarity=toy_similarity,
    has_features=True,
    features_tag="toy",
    # the library stores each exemplar's mean frame; a new segment is compared by its own
    recognition=euclidean_recognition("toy", lambda settings, s: s.values.mean(axis=0)),
)


@pytest.fixture(scope="module")
def toy_run(tmp_path_factory, blocks):
    folder = tmp_path_factory.mktemp("toy")
    uri = f"sqlite:///{folder / 'mlflow.db'}"
    instance = dg.DagsterInstance.ephemeral()
    instance.add_dynamic_partitions("datasets", ["blocks"])
    with pytest.MonkeyPatch.context() as patch:
        patch.setitem(MODEL_BY_ID, "toy", TOY)  # registered: the library knows the id
        assets = model_assets(TOY)
        result = dg.materialize(
            [capture, segments, *assets],
            partition_key="blocks",
            resources={
                "mlflow": MLflowTracking(tracking_uri=uri),
                "ap_messages": APMessageStore(base_dir=str(folder / "messages")),
                "io_manager": StoredValues(base_dir=str(folder / "storage")),
            },
            instance=instance,
        )
        library = load_library(library_dir() / "blocks-toy.json")
        recognised = recognize(library, list(blocks.recordings[:3]))
    return result, assets, uri, recognised


def test_a_registered_model_gets_its_whole_branch(toy_run):
    result, assets, _, _ = toy_run
    assert result.success
    names = {key.to_user_string() for a in assets for key in a.keys}
    clusterings = {f"{b.stem}_toy" for b in baselines_for(has_features=True)}
    expected = {
        "toy_models",
        "toy_similarity",
        "ap_toy",
        *clusterings,
        "preference_sweep_toy",
        "subset_then_full_toy",
        "evaluation_toy",
        "experiments_toy",
        "generated_toy",
        "motion_library_toy",
    }
    assert names == expected
    materialized = {
        e.asset_key.to_user_string() for e in result.all_events if e.is_step_materialization
    }
    assert expected <= materialized


def test_the_toy_branch_computes_the_toy_model(toy_run, blocks):
    result, _, _, _ = toy_run
    segments_value = result.output_for_node("segments")
    similarity = result.output_for_node("toy_similarity")
    means = np.stack([s.values.mean(axis=0) for s in segments_value])
    np.testing.assert_allclose(similarity.matrix, negative_euclidean(means))
    ap = result.output_for_node("ap_toy")
    assert ap.model == "toy" and len(ap.labels) == len(segments_value)
    rows = result.output_for_node("experiments_toy").rows
    assert set(rows["model"]) == {"toy"} and set(rows["features"]) == {"toy"}


def test_the_toy_branch_logs_to_mlflow_and_recognises(toy_run):
    _, _, uri, recognised = toy_run
    client = mlflow.MlflowClient(tracking_uri=uri)
    experiment = client.get_experiment_by_name("motion-prototypes")
    runs = client.search_runs([experiment.experiment_id], "tags.model = 'toy'")
    algorithms = {run.data.tags["algorithm"] for run in runs}
    assert {"ap", "library", "generation", "ap-sweep", "ap-median"} <= algorithms
    assert len(recognised) >= 3 and recognised["distance"].notna().all()

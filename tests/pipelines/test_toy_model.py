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
from motion.baselines import registry as algorithms
from motion.baselines.clusterers import Clustering
from motion.baselines.registry import DISTANCES, Baseline, Report, baselines_for
from motion.data.segmentation import Segment
from motion.library import load_library, recognize
from motion.models import (
    MODEL_BY_ID,
    MotionModel,
    Similarities,
    euclidean_recognition,
)
from motion.settings import NoSettings, Settings, setting
from motion.similarity.matrices import negative_euclidean
from pipelines.definitions import model_assets
from resources.ap_messages import APMessageStore
from resources.mlflow_tracking import MLflowTracking
from resources.paths import library_dir
from resources.stored_values import StoredValues
from tests.conftest import mlflow_store, throwaway_resources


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
    uri = mlflow_store(folder)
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


# A toy baseline, registered as docs/development.md says ("Adding a baseline"): its function,
# its record in motion.baselines.registry.BASELINES, this test.
def nearest_of_the_first(inputs, n_clusters: int, settings) -> Clustering:
    """Every segment with the nearest of the first ``n_clusters`` segments."""
    labels = np.argmin(inputs.distances[:, :n_clusters], axis=1)
    return Clustering(labels=labels, exemplars=np.arange(n_clusters), details={"spread": 1.5})


def spread_report(clustering, settings, truth, rerun) -> Report:
    return Report(metrics={"toy_spread": clustering.details["spread"]})


TOY_BASELINE = Baseline(
    "toy-first",
    DISTANCES,
    NoSettings,
    nearest_of_the_first,
    "Nearest of the first K segments",
    dense_arrays=1.0,
    report=spread_report,
)


@pytest.fixture(scope="module")
def toy_baseline_run(tmp_path_factory):
    folder = tmp_path_factory.mktemp("toy-baseline")
    uri = mlflow_store(folder)
    instance = dg.DagsterInstance.ephemeral()
    instance.add_dynamic_partitions("datasets", ["blocks"])
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(algorithms, "BASELINES", (*algorithms.BASELINES, TOY_BASELINE))
        patch.setitem(algorithms.BY_ID, TOY_BASELINE.id, TOY_BASELINE)
        wanted = ("trajectory_models", "trajectory_similarity", "ap_trajectory")
        assets = model_assets(MODEL_BY_ID["trajectory"])  # the branch; ``wanted`` of it run
        chosen = [
            key
            for a in assets
            for key in a.keys
            if key.to_user_string() in {*wanted, "toy_first_trajectory"}
        ]
        result = dg.materialize(
            [capture, segments, *assets],
            selection=[capture.key, segments.key, *chosen],
            partition_key="blocks",
            resources=throwaway_resources(folder),
            instance=instance,
        )
    return result, uri


def test_a_registered_baseline_gets_its_asset_run_and_row(toy_baseline_run):
    result, uri = toy_baseline_run
    assert result.success
    ap = result.output_for_node("ap_trajectory")
    toy = result.output_for_node("toy_first_trajectory")
    assert toy.algorithm == "toy-first" and toy.n_clusters == ap.n_clusters
    client = mlflow.MlflowClient(tracking_uri=uri)
    experiment = client.get_experiment_by_name("motion-prototypes")
    (run,) = client.search_runs([experiment.experiment_id], "tags.algorithm = 'toy-first'")
    assert run.data.metrics["toy_spread"] == 1.5  # its report, logged
    assert run.data.params["n_clusters"] == str(ap.n_clusters)


def test_every_registered_baseline_has_a_memory_figure_and_a_report(blocks):
    """A record that describes itself (issue 38): each baseline's memory figure and report
    run on a real clustering, and what the report says reaches params, details or metrics."""
    rng = np.random.default_rng(0)
    features = rng.normal(size=(30, 4))
    inputs = algorithms.Inputs.from_similarity(negative_euclidean(features), features)
    truth = np.repeat([0, 1, 2], 10)
    for baseline in algorithms.BASELINES:
        assert baseline.dense_arrays > 0, baseline.id
        settings = baseline.settings()
        clustering = baseline.cluster(inputs, 3, settings)
        report = baseline.report(
            clustering, settings, truth, lambda other, b=baseline: b.cluster(inputs, 3, other)
        )
        assert isinstance(report, Report), baseline.id
        if baseline.id.startswith("hac"):
            assert "exact_level" in report.metrics
        if baseline.id in ("kmeans", "kmedoids"):
            assert report.metrics["inertia"] == clustering.details["inertia"]
        if baseline.id == "kmeans":
            assert {"ari_kmeanspp", "ari_random"} <= set(report.metrics)
        if baseline.id == "spectral":
            assert report.params["sigma"] == clustering.details["sigma"]

"""Above `research_sample` segments the research assets of a branch (experiments, sweep,
subset check) run on a seeded sample and say so, in the metadata, MLflow and the report's
notes; what they compute on it is what the domain functions compute on the sampled matrix.
The blocks data set (24 segments) with research_sample 12 stands for a big one."""

import dagster as dg
import mlflow
import numpy as np
import pytest

from assets_defs.capture import capture
from assets_defs.segments import segments
from motion.ap.sweep import sweep_preferences
from motion.models import MODEL_BY_ID
from motion.settings import RESEARCH_SEED, SWEEP_POINTS, APSettings
from motion.similarity.matrices import research_sample
from pipelines.definitions import model_assets
from tests.conftest import mlflow_store, throwaway_resources

SAMPLE = 12
# 12 of the 24 blocks segments are too few for AP to reach exactly the 4 true classes on every
# model; the experiments say so in that warning and merge clusters down to 4, as designed
pytestmark = pytest.mark.filterwarnings("ignore:no preference gives exactly")
RESEARCH = ("experiments_dmp", "preference_sweep_dmp", "subset_then_full_dmp")
# a model whose models are one object, not one per segment, and that has no variants
TRAJECTORY = {"trajectory_models", "trajectory_similarity", "experiments_trajectory"}
NOTE = f"on a seeded sample of {SAMPLE} of 24 segments (research_sample {SAMPLE}, seed 0)"


@pytest.fixture(scope="module")
def sampled(tmp_path_factory):
    folder = tmp_path_factory.mktemp("research-sample")
    uri = mlflow_store(folder)
    instance = dg.DagsterInstance.ephemeral()
    instance.add_dynamic_partitions("datasets", ["blocks"])
    wanted = {"dmp_models", "dmp_similarity", "ap_dmp", *RESEARCH}
    assets = [
        a
        for model in ("dmp", "trajectory")
        for a in model_assets(MODEL_BY_ID[model])
        if {k.to_user_string() for k in a.keys} & (wanted | TRAJECTORY)
    ]
    sampled = (*RESEARCH, "experiments_trajectory")
    result = dg.materialize(
        [capture, segments, *assets],
        partition_key="blocks",
        run_config={"ops": {name: {"config": {"research_sample": SAMPLE}} for name in sampled}},
        resources=throwaway_resources(folder),
        instance=instance,
    )
    assert result.success
    return result, uri


def _metadata(result, asset):
    [event] = [
        e
        for e in result.get_asset_materialization_events()
        if e.asset_key.to_user_string() == asset
    ]
    return event.materialization.metadata


def test_each_research_asset_says_it_ran_on_the_sample(sampled):
    result, uri = sampled
    assert NOTE in _metadata(result, "preference_sweep_dmp")["research_sample"].value
    assert NOTE in _metadata(result, "subset_then_full_dmp")["research_sample"].value
    for name in ("experiments_dmp", "experiments_trajectory"):
        experiments = result.output_for_node(name)
        assert any(NOTE in note for note in experiments.notes), name
        assert set(experiments.rows["n_segments"]) == {SAMPLE}, name
    # the clustering itself saw every segment
    assert len(result.output_for_node("ap_dmp").labels) == 24
    mlflow.set_tracking_uri(uri)
    runs = mlflow.search_runs(experiment_names=["motion-prototypes"])
    research = runs[
        runs["tags.algorithm"].isin(["ap-sweep", "ap-subset"])
        | (runs["tags.experiment"] == "results")
    ]
    assert len(research) > 2
    assert set(research["params.research_sample"]) == {str(SAMPLE)}
    assert set(research["params.research_seed"]) == {str(RESEARCH_SEED)}
    ap = runs[runs["tags.algorithm"] == "ap"]
    assert "params.research_sample" not in ap or ap["params.research_sample"].isna().all()


def test_the_sweep_on_the_sample_is_the_sweep_of_the_sampled_matrix(sampled):
    result, _ = sampled
    similarity = result.output_for_node("dmp_similarity")
    indices = research_sample(24, SAMPLE, RESEARCH_SEED)
    direct = sweep_preferences(
        similarity.matrix[np.ix_(indices, indices)],
        SWEEP_POINTS,
        similarity.true_labels[indices],
        **APSettings.resolve(similarity.defaults, "dmp").options(),
    )
    stored = result.output_for_node("preference_sweep_dmp")
    np.testing.assert_array_equal(stored.grid, direct.grid)
    assert stored.table["n_clusters"].tolist() == direct.table["n_clusters"].tolist()


def test_the_consensus_and_the_levels_of_a_sampled_sweep(tmp_path, monkeypatch):
    """A sweep on the research sample: model_consensus groups the sampled segments (the others
    -1) from the run's one model, and ap_dmp, which saw every segment, names the sample instead
    of showing levels that are not of its similarity. (An in-process materialize of a selection
    says its models by $MOTION_MODELS: its run carries no asset selection.)"""
    from pipelines.definitions import ASSETS

    monkeypatch.setenv("MOTION_MODELS", "dmp")

    instance = dg.DagsterInstance.ephemeral()
    instance.add_dynamic_partitions("datasets", ["blocks"])
    selection = ["capture", "segments", "dmp_models", "dmp_similarity", "preference_sweep_dmp"]
    result = dg.materialize(
        ASSETS,
        selection=[*selection, "ap_dmp", "model_consensus"],
        partition_key="blocks",
        run_config={"ops": {"preference_sweep_dmp": {"config": {"research_sample": SAMPLE}}}},
        resources=throwaway_resources(tmp_path),
        instance=instance,
    )
    assert result.success
    found = result.output_for_node("model_consensus")
    assert found.details["models"] == ["dmp"] and found.params["research_sample"] == SAMPLE
    chosen = research_sample(24, SAMPLE, RESEARCH_SEED)
    np.testing.assert_array_equal(np.flatnonzero(found.labels >= 0), np.sort(chosen))
    assert set(found.exemplars) <= set(chosen)
    levels = _metadata(result, "ap_dmp")["levels"].value
    assert "preference_sweep_dmp holds the levels of a research sample" in levels

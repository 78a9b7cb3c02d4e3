"""A step whose dense arrays exceed the memory budget does not drive the machine into swap: AP
switches to leveraged AP on the similarity's columns and says so; a step that cannot fit at
all stops before it allocates, with one line naming what it needs and the budget. On blocks
(24 segments) the DMP similarity needs 9 kB (2 arrays of 24 x 24 float64), dense AP 18 kB (4
arrays), leveraged AP the similarity (4.5 kB) and 288 bytes per candidate column."""

import dagster as dg
import numpy as np
from sklearn.metrics import adjusted_rand_score
from upath import UPath

from assets_defs.capture import capture
from assets_defs.segments import segments
from motion.ap.engine import affinity_propagation
from motion.models import MODEL_BY_ID
from pipelines.definitions import model_assets
from resources.stored_values import load_value
from tests.conftest import nested_runs, throwaway_resources

UPSTREAM = {"dmp_models", "dmp_similarity"}


def materialize(tmp_path, instance, wanted: set[str], with_stages: bool, run_config=None):
    assets = [
        a for a in model_assets(MODEL_BY_ID["dmp"]) if {k.to_user_string() for k in a.keys} & wanted
    ]
    # what is not selected is read from the stored values of the run before
    chosen = [key for a in assets for key in a.keys if key.to_user_string() in wanted]
    return dg.materialize(
        [capture, segments, *model_assets(MODEL_BY_ID["dmp"])],
        selection=chosen + ([capture.key, segments.key] if with_stages else []),
        partition_key="blocks",
        resources=throwaway_resources(tmp_path),
        instance=instance,
        run_config=run_config,
        raise_on_error=False,
    )


def blocks_instance():
    instance = dg.DagsterInstance.ephemeral()
    instance.add_dynamic_partitions("datasets", ["blocks"])
    return instance


def test_ap_over_the_budget_runs_leveraged_ap_and_says_so(tmp_path, monkeypatch):
    """Upstream at the machine's budget; then AP at 7.5 kB: 10 candidate columns fit."""
    instance = blocks_instance()
    assert materialize(tmp_path, instance, UPSTREAM, with_stages=True).success
    monkeypatch.setenv("MOTION_MEMORY_BUDGET_GB", str(7_500 / 2**30))
    result = materialize(tmp_path, instance, {"ap_dmp"}, with_stages=False)
    assert result.success
    ap = result.output_for_node("ap_dmp")
    assert ap.params["ap_engine"] == "leveraged"
    assert ap.params["leveraged_candidates"] == 10  # (7,500 - 4,608) // 288, the budget's cap
    assert ap.details["note"].startswith("leveraged AP (10 candidates, ")
    [event] = result.get_asset_materialization_events()
    assert event.materialization.metadata["note"].value == ap.details["note"]
    assert "levels" not in event.materialization.metadata  # no sweep stored: no levels shown
    messages = [record.message for record in instance.all_logs(result.run_id)]
    assert any(
        "dense AP at n = 24 needs about 18.0 kB, over the memory budget" in m for m in messages
    )
    # the partition dense AP finds at the same preference, on the same similarity
    S = load_value(UPath(tmp_path / "storage" / "dmp_similarity" / "blocks")).matrix
    dense = affinity_propagation(S, preference=ap.params["preference_value"])
    assert ap.n_clusters == dense.n_clusters == 4
    assert adjusted_rand_score(dense.labels, ap.labels) == 1.0
    assert np.array_equal(ap.labels[ap.exemplars], np.arange(4))
    logged = nested_runs(f"sqlite:///{tmp_path / 'mlflow.db'}")
    row = logged[logged["tags.algorithm"] == "ap"].iloc[0]
    assert row["params.ap_engine"] == "leveraged" and row["tags.note"] == ap.details["note"]
    # the label-free preference: the sweep's choice (on all 24 here: fewer than the sample)
    config = {"ops": {"ap_dmp": {"config": {"preference": "silhouette"}}}}
    chosen = materialize(tmp_path, instance, {"ap_dmp"}, with_stages=False, run_config=config)
    assert chosen.success
    assert chosen.output_for_node("ap_dmp").params["preference_mode"] == "silhouette"
    messages = [record.message for record in instance.all_logs(chosen.run_id)]
    assert any("preference 'silhouette' chosen on all 24 segments: " in m for m in messages)


def test_a_baseline_over_the_budget_is_skipped_with_its_reason_and_the_comparison_reports(
    tmp_path, monkeypatch
):
    """12 kB: the similarity (9 kB), K-medoids (2 arrays: 9 kB) and HAC (1.5) run, AP runs
    leveraged, spectral clustering (3 arrays: 13.5 kB) is skipped, and the DMP comparison
    (evaluation_dmp) still reports, with spectral's row saying why."""
    monkeypatch.setenv("MOTION_MEMORY_BUDGET_GB", str(12_000 / 2**30))
    instance = blocks_instance()
    result = dg.materialize(
        [capture, segments, *model_assets(MODEL_BY_ID["dmp"])],
        selection="*evaluation_dmp",
        partition_key="blocks",
        resources=throwaway_resources(tmp_path),
        instance=instance,
    )
    assert result.success
    assert result.output_for_node("ap_dmp").params["ap_engine"] == "leveraged"
    spectral = result.output_for_node("spectral_dmp")
    reason = "spectral_dmp at n = 24 segments needs about 13.5 kB (3 dense 24 x 24 float64"
    assert spectral.details["note"].startswith(f"skipped: {reason}")
    assert spectral.n_clusters == 0 and spectral.scores == {}
    assert result.output_for_node("kmedoids_dmp").n_clusters == 4  # 9 kB: it fits
    assert result.output_for_node("hac_ward_dmp").n_clusters == 4
    table = result.output_for_node("evaluation_dmp").set_index("algorithm")
    assert table.loc["spectral", "note"].startswith(f"skipped: {reason}")
    assert table.loc["spectral", "n_clusters"] == 0 and np.isnan(table.loc["spectral", "ari"])
    assert table.loc["ap", "ari"] == 1.0 and table.loc["ap", "note"].startswith("leveraged AP")
    messages = [record.message for record in instance.all_logs(result.run_id)]
    assert any(f"spectral on dmp · blocks skipped: {reason}" in m for m in messages)
    logged = nested_runs(f"sqlite:///{tmp_path / 'mlflow.db'}")
    row = logged[logged["tags.algorithm"] == "spectral"].iloc[0]
    assert row["tags.note"].startswith("skipped: ") and row["metrics.n_clusters"] == 0


def test_ap_that_cannot_fit_even_leveraged_stops_in_one_line(tmp_path, monkeypatch):
    """5 kB: not even leveraged AP's similarity and two candidate columns (5.2 kB) fit."""
    instance = blocks_instance()
    assert materialize(tmp_path, instance, UPSTREAM, with_stages=True).success
    monkeypatch.setenv("MOTION_MEMORY_BUDGET_GB", str(5_000 / 2**30))
    result = materialize(tmp_path, instance, {"ap_dmp"}, with_stages=False)
    [failure] = [e for e in result.all_events if e.event_type_value == "STEP_FAILURE"]
    message = failure.step_failure_data.user_failure_data.description
    assert message.startswith("ap_dmp at n = 24 segments: leveraged AP needs its 24 x 24")
    assert "\n" not in message

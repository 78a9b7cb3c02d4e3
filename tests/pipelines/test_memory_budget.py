"""A step whose dense arrays exceed the memory budget stops before it allocates, with one
line naming what it needs and the budget; the steps that fit run. On blocks (24 segments) a
budget of 12 kB lets the DMP similarity (2 arrays of 24 x 24: 9 kB) through and stops AP (4
arrays: 18 kB)."""

import dagster as dg

from assets_defs.capture import capture
from assets_defs.segments import segments
from motion.models import MODEL_BY_ID
from pipelines.definitions import model_assets
from tests.conftest import throwaway_resources


def test_ap_over_the_budget_stops_in_one_line_and_the_similarity_that_fits_runs(
    tmp_path, monkeypatch
):
    monkeypatch.setenv("MOTION_MEMORY_BUDGET_GB", str(12_000 / 2**30))
    instance = dg.DagsterInstance.ephemeral()
    instance.add_dynamic_partitions("datasets", ["blocks"])
    wanted = {"dmp_models", "dmp_similarity", "ap_dmp"}
    assets = [
        a for a in model_assets(MODEL_BY_ID["dmp"]) if {k.to_user_string() for k in a.keys} & wanted
    ]
    result = dg.materialize(
        [capture, segments, *assets],
        partition_key="blocks",
        resources=throwaway_resources(tmp_path),
        instance=instance,
        raise_on_error=False,
    )
    assert not result.success
    done = {e.asset_key.to_user_string() for e in result.get_asset_materialization_events()}
    assert "dmp_similarity" in done and "ap_dmp" not in done
    [failure] = [e for e in result.all_events if e.event_type_value == "STEP_FAILURE"]
    assert failure.step_key == "ap_dmp"
    message = failure.step_failure_data.user_failure_data.description
    assert message.startswith("ap_dmp at n = 24 segments needs about 18.0 kB (4 dense 24 x 24")
    assert "\n" not in message

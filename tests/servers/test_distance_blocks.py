"""The HMM distances scored in blocks on a Dask cluster: a `distributed.LocalCluster` of two
worker processes on 127.0.0.1, its address given as `hmm_similarity`'s `scheduler_address`
config or as DASK_SCHEDULER_ADDRESS; the similarity equals the one computed in the step's own
process, and the workers scored every block. An address nobody answers at fails the step in one
line naming it."""

import math
from collections import Counter

import dagster as dg
import numpy as np
import pytest
from distributed import Client, LocalCluster

import motion.hmm
import resources.distance_workers
from assets_defs.capture import capture
from assets_defs.segments import segments
from motion.models import MODEL_BY_ID
from pipelines.definitions import model_assets
from tests.conftest import throwaway_resources

HMM = ["capture", "segments", "hmm_models", "hmm_similarity"]


@pytest.fixture(scope="module")
def cluster():
    with LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None
    ) as local:
        yield local


def hmm_similarity(folder, config=None):
    """Materialize the HMM branch up to its similarity on blocks; (the run, S)."""
    instance = dg.DagsterInstance.ephemeral()
    instance.add_dynamic_partitions("datasets", ["blocks"])
    result = dg.materialize(
        [capture, segments, *model_assets(MODEL_BY_ID["hmm"])],
        selection=HMM,
        partition_key="blocks",
        resources=throwaway_resources(folder),
        instance=instance,
        run_config={"ops": {"hmm_similarity": {"config": config}}} if config else None,
        raise_on_error=False,
    )
    return result, instance


def scored_blocks(client: Client) -> dict[str, int]:
    """How many distance blocks each worker has run (its finished ``_scored_block`` tasks)."""
    # a worker's transition log: (key, from state, to state, stimulus, time) per transition
    return client.run(
        lambda dask_worker: sum(
            1
            for entry in dask_worker.state.log
            if "_scored_block" in str(entry[0]) and entry[2] == "memory"
        )
    )


def test_the_distances_scored_on_the_cluster_are_those_scored_here(cluster, tmp_path, monkeypatch):
    monkeypatch.setattr(motion.hmm, "SEQUENCES_PER_BLOCK", 4)  # blocks has 24 sequences
    here, _ = hmm_similarity(tmp_path / "here")
    assert here.success
    address = cluster.scheduler_address
    with Client(address) as client:
        before = sum(scored_blocks(client).values())  # the other tests' blocks
    there, instance = hmm_similarity(tmp_path / "there", {"scheduler_address": address})
    assert there.success
    S_here = here.output_for_node("hmm_similarity").matrix
    S_there = there.output_for_node("hmm_similarity").matrix
    np.testing.assert_allclose(S_there, S_here, rtol=1e-12, atol=1e-12)
    messages = [record.message for record in instance.all_logs(there.run_id)]
    assert any(
        f"distances scored in blocks by the Dask cluster at {address}" in m for m in messages
    )
    # one sampled sequence per segment, scored in blocks of 4 per group of equal length
    lengths = Counter(segment.n_frames for segment in there.output_for_node("segments"))
    with Client(address) as client:
        per_worker = scored_blocks(client)
    assert len(per_worker) == 2  # both connected
    blocks = sum(math.ceil(count / 4) for count in lengths.values())
    assert sum(per_worker.values()) - before == blocks


def test_the_address_can_come_from_dask_scheduler_address(cluster, tmp_path, monkeypatch):
    monkeypatch.setattr(motion.hmm, "SEQUENCES_PER_BLOCK", 6)
    monkeypatch.setenv("DASK_SCHEDULER_ADDRESS", cluster.scheduler_address)
    result, instance = hmm_similarity(tmp_path)
    assert result.success
    messages = [record.message for record in instance.all_logs(result.run_id)]
    assert any(f"by the Dask cluster at {cluster.scheduler_address}" in m for m in messages)


def test_a_scheduler_that_does_not_answer_fails_the_step_in_one_line(tmp_path, monkeypatch):
    monkeypatch.setattr(resources.distance_workers, "CONNECT_TIMEOUT", 2)
    address = "tcp://127.0.0.1:9"  # the discard port: nothing listens
    result, _ = hmm_similarity(tmp_path, {"scheduler_address": address})
    assert not result.success
    [failure] = [e for e in result.all_events if e.event_type_value == "STEP_FAILURE"]
    assert failure.step_key == "hmm_similarity"
    message = failure.step_failure_data.user_failure_data.description
    assert message.startswith(f"the Dask scheduler at {address} (scheduler_address or ")
    assert "\n" not in message

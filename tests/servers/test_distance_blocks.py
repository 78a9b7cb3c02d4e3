"""The HMM and DTW distances computed in blocks on a Dask cluster: a `distributed.LocalCluster`
of two worker processes on 127.0.0.1, its address given as the similarity's
`scheduler_address` config or as DASK_SCHEDULER_ADDRESS; the similarity equals the one
computed in the step's own process (DTW's bit for bit), and the workers ran every block. On
candidate pairs, the similarity's scale search and ap_hmm's columns run there too, and AP's
answer is the in-process one. An address nobody answers at fails the step in one line naming
it."""

import math
from collections import Counter

import dagster as dg
import numpy as np
import pytest
from distributed import Client, LocalCluster, get_task_stream

import motion.models.dtw.distance
import motion.models.hmm.distance
import motion.similarity.candidate_pairs
import motion.similarity.pair_distances
import resources.distance_workers
from assets_defs.capture import capture
from assets_defs.segments import segments
from motion.models import MODEL_BY_ID
from pipelines.definitions import model_assets
from tests.conftest import throwaway_resources

HMM = ["capture", "segments", "hmm_models", "hmm_similarity"]
DTW = ["capture", "segments", "dtw_models", "dtw_similarity"]


@pytest.fixture(scope="module")
def cluster():
    with LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address="127.0.0.1:0",
    ) as local:
        yield local


def similarity_of(folder, config=None, model="hmm"):
    """Materialize ``model``'s branch up to its similarity on blocks; (the run, its instance)."""
    instance = dg.DagsterInstance.ephemeral()
    instance.add_dynamic_partitions("datasets", ["blocks"])
    result = dg.materialize(
        [capture, segments, *model_assets(MODEL_BY_ID[model])],
        selection=HMM if model == "hmm" else DTW,
        partition_key="blocks",
        resources=throwaway_resources(folder),
        instance=instance,
        run_config={"ops": {f"{model}_similarity": {"config": config}}} if config else None,
        raise_on_error=False,
    )
    return result, instance


def scored_blocks(client: Client, task: str = "_scored_block") -> dict[str, int]:
    """How many distance blocks each worker has run (its finished ``task`` tasks)."""
    # a worker's transition log: (key, from state, to state, stimulus, time) per transition
    return client.run(
        lambda dask_worker: sum(
            1 for entry in dask_worker.state.log if task in str(entry[0]) and entry[2] == "memory"
        )
    )


def test_the_distances_scored_on_the_cluster_are_those_scored_here(cluster, tmp_path, monkeypatch):
    monkeypatch.setattr(
        motion.models.hmm.distance, "SEQUENCES_PER_BLOCK", 4
    )  # blocks has 24 sequences
    here, _ = similarity_of(tmp_path / "here")
    assert here.success
    address = cluster.scheduler_address
    with Client(address) as client:
        before = sum(scored_blocks(client).values())  # the other tests' blocks
    there, instance = similarity_of(tmp_path / "there", {"scheduler_address": address})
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


def test_the_dtw_distances_on_the_cluster_are_those_computed_here_bit_for_bit(
    cluster, tmp_path, monkeypatch
):
    monkeypatch.setattr(
        motion.models.dtw.distance, "PAIRS_PER_BLOCK", 60
    )  # blocks: 24 x 23 / 2 = 276 pairs
    here, _ = similarity_of(tmp_path / "here", model="dtw")
    assert here.success
    address = cluster.scheduler_address
    with Client(address) as client:
        before = sum(scored_blocks(client, "_upper_rows").values())
    there, _ = similarity_of(tmp_path / "there", {"scheduler_address": address}, model="dtw")
    assert there.success
    S_here = here.output_for_node("dtw_similarity").matrix
    assert np.array_equal(there.output_for_node("dtw_similarity").matrix, S_here)
    expected = len(motion.models.dtw.distance.upper_triangle_blocks(len(S_here), 60))
    with Client(address) as client:
        assert sum(scored_blocks(client, "_upper_rows").values()) - before == expected > 1


def test_the_address_can_come_from_dask_scheduler_address(cluster, tmp_path, monkeypatch):
    monkeypatch.setattr(motion.models.hmm.distance, "SEQUENCES_PER_BLOCK", 6)
    monkeypatch.setenv("DASK_SCHEDULER_ADDRESS", cluster.scheduler_address)
    result, instance = similarity_of(tmp_path)
    assert result.success
    messages = [record.message for record in instance.all_logs(result.run_id)]
    assert any(f"by the Dask cluster at {cluster.scheduler_address}" in m for m in messages)


def test_a_scheduler_that_does_not_answer_fails_the_step_in_one_line(tmp_path, monkeypatch):
    monkeypatch.setattr(resources.distance_workers, "CONNECT_TIMEOUT", 2)
    address = "tcp://127.0.0.1:9"  # the discard port: nothing listens
    result, _ = similarity_of(tmp_path, {"scheduler_address": address})
    assert not result.success
    [failure] = [e for e in result.all_events if e.event_type_value == "STEP_FAILURE"]
    assert failure.step_key == "hmm_similarity"
    message = failure.step_failure_data.user_failure_data.description
    assert message.startswith(f"the Dask scheduler at {address} (scheduler_address or ")
    assert "\n" not in message


def test_candidate_pairs_on_the_cluster_give_the_answer_computed_here(
    cluster, tmp_path, monkeypatch
):
    # 24 segments: tasks of 400 pairs, so that the scale search and AP's columns are several
    # tasks (40 pairs made thousands, a minute of Dask's overhead for the same check), and
    # nearest-neighbour tasks of 100 query-segment pairs (the scale search's start)
    monkeypatch.setattr(motion.similarity.pair_distances, "PAIRS_PER_TASK", 400)
    monkeypatch.setattr(motion.similarity.candidate_pairs, "NEIGHBOUR_PAIRS_PER_TASK", 100)
    address = cluster.scheduler_address
    selection = [*HMM, "ap_hmm"]

    def branch(folder, on_cluster: bool):
        where = {"scheduler_address": address} if on_cluster else {}
        config = {"hmm_similarity": {"pairs": "candidates", **where}, "ap_hmm": where}
        return branch_run("hmm", folder, selection, config)

    here, _ = branch(tmp_path / "here", on_cluster=False)
    with Client(address) as client, get_task_stream(client) as stream:
        # the scheduler's record of every task in the block (a worker's own log keeps only
        # its last transitions, too few for the tasks of a whole branch)
        there, messages = branch(tmp_path / "there", on_cluster=True)
    ran = {task: tasks_ran(stream, task) for task in TASKS_OF_PAIRS}
    assert ran["_pairs_task"] > 0  # the scale search's pairs (the 20,000 random pairs too)
    assert ran["_distances_task"] > 0  # AP's columns, the exemplar refinement
    assert ran["_neighbours_task"] > 0  # the scale search's start: the proxy's neighbours
    for step in ("candidate-pair distances computed", "candidate-pair columns computed"):
        assert any(f"{step} by the Dask cluster at {address}" in m for m in messages)
    S_here = here.output_for_node("hmm_similarity").matrix
    S_there = there.output_for_node("hmm_similarity").matrix
    np.testing.assert_allclose(S_there.scales, S_here.scales, rtol=1e-12)
    ap_here, ap_there = here.output_for_node("ap_hmm"), there.output_for_node("ap_hmm")
    assert np.array_equal(ap_there.labels, ap_here.labels)
    assert np.array_equal(ap_there.exemplars, ap_here.exemplars)
    assert ap_there.params["preference_value"] == pytest.approx(
        ap_here.params["preference_value"], rel=1e-12
    )


TASKS_OF_PAIRS = ("_pairs_task", "_distances_task", "_neighbours_task")


def tasks_ran(stream, task: str) -> int:
    """How many ``task`` tasks the scheduler's task stream recorded (every worker's)."""
    return sum(task in str(record["key"]) for record in stream.data)


def rocket_branch(folder, selection, config: dict):
    return branch_run("rocket", folder, selection, config)


def branch_run(model: str, folder, selection, config: dict):
    """Materialize ``model``'s branch's ``selection`` on blocks with the ops' ``config``
    ({op: config}): (the run, its log messages)."""
    instance = dg.DagsterInstance.ephemeral()
    instance.add_dynamic_partitions("datasets", ["blocks"])
    result = dg.materialize(
        [capture, segments, *model_assets(MODEL_BY_ID[model])],
        selection=selection,
        partition_key="blocks",
        resources=throwaway_resources(folder),
        instance=instance,
        run_config={"ops": {op: {"config": c} for op, c in config.items()}},
        raise_on_error=False,
    )
    assert result.success
    return result, [record.message for record in instance.all_logs(result.run_id)]


def test_the_rocket_distances_on_the_cluster_are_those_computed_here_bit_for_bit(
    cluster, tmp_path, monkeypatch
):
    # blocks: 24 x 24 distances in tasks of at most 40 pairs: one row of 24 per task
    monkeypatch.setattr(motion.similarity.pair_distances, "PAIRS_PER_TASK", 40)
    address = cluster.scheduler_address
    selection = ["capture", "segments", "rocket_models", "rocket_similarity"]
    here, _ = rocket_branch(tmp_path / "here", selection, {})
    with Client(address) as client, get_task_stream(client) as stream:
        there, messages = rocket_branch(
            tmp_path / "there", selection, {"rocket_similarity": {"scheduler_address": address}}
        )
    S_here = here.output_for_node("rocket_similarity").matrix
    assert np.array_equal(there.output_for_node("rocket_similarity").matrix, S_here)
    assert tasks_ran(stream, "_distances_task") == len(S_here)  # one row of 24 per task
    assert any(
        f"distances scored in blocks by the Dask cluster at {address}" in m for m in messages
    )


def test_rocket_candidate_pairs_on_the_cluster_give_the_answer_computed_here(
    cluster, tmp_path, monkeypatch
):
    """ap_rocket on candidate pairs (the path at 100,000 segments): its columns as tasks on the
    cluster, the labels, exemplars and preference those of the run in the step's process."""
    monkeypatch.setattr(motion.similarity.pair_distances, "PAIRS_PER_TASK", 40)
    address = cluster.scheduler_address
    selection = ["capture", "segments", "rocket_models", "rocket_similarity", "ap_rocket"]
    pairs = {"pairs": "candidates"}
    here, _ = rocket_branch(tmp_path / "here", selection, {"rocket_similarity": pairs})
    where = {"scheduler_address": address}
    with Client(address) as client, get_task_stream(client) as stream:
        there, messages = rocket_branch(
            tmp_path / "there",
            selection,
            {"rocket_similarity": {**pairs, **where}, "ap_rocket": where},
        )
    assert tasks_ran(stream, "_distances_task") > 1  # AP's columns, the refinement
    assert any(
        f"candidate-pair columns computed by the Dask cluster at {address}" in m for m in messages
    )
    ap_here, ap_there = here.output_for_node("ap_rocket"), there.output_for_node("ap_rocket")
    assert ap_here.params["ap_engine"] == ap_there.params["ap_engine"] == "leveraged"
    assert np.array_equal(ap_there.labels, ap_here.labels)
    assert np.array_equal(ap_there.exemplars, ap_here.exemplars)
    assert ap_there.params["preference_value"] == ap_here.params["preference_value"]


def test_the_proxy_neighbours_found_by_tasks_are_those_found_here(cluster, monkeypatch):
    """The nearest-neighbour search in blocks of queries on the workers: the same neighbours,
    in the same order, as one index here; an ask below a task's size runs here."""
    monkeypatch.setattr(motion.similarity.candidate_pairs, "NEIGHBOUR_PAIRS_PER_TASK", 500)
    rng = np.random.default_rng(0)
    proxy = rng.normal(size=(100, 5))
    queries = rng.choice(100, 30, replace=False)
    here = motion.similarity.candidate_pairs.proxy_neighbours(proxy, queries, 7)
    with Client(cluster.scheduler_address) as client:
        runner = resources.distance_workers.DaskBlocks(client)
        with get_task_stream(client) as stream:
            there = motion.similarity.candidate_pairs.proxy_neighbours(proxy, queries, 7, runner)
        assert tasks_ran(stream, "_neighbours_task") == 6  # 500 pairs per task: 5 queries
        with get_task_stream(client) as stream:
            few = motion.similarity.candidate_pairs.proxy_neighbours(proxy, queries[:4], 7, runner)
        assert tasks_ran(stream, "_neighbours_task") == 0  # 400 pairs: here
    assert np.array_equal(there, here)
    assert np.array_equal(few, here[:4])
    assert (here[:, 0] == queries).all()  # each query is its own nearest

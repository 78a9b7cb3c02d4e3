"""Issue 51: the library a user builds in Python (motion.library.library_from_dataset) clusters
as the pipeline's ap_<model> does at any size, because both call motion.ap.policy.cluster.
Above PREFERENCE_SAMPLE segments (blocks x 22: 528) the policy's size rules are in play: the
preference chosen on a sample and scaled, the degenerate guard; over the memory budget,
leveraged AP. Both ways, the same groups and exemplars."""

import dagster as dg
import pytest

from assets_defs.capture import capture
from assets_defs.segments import segments
from motion.data.blocks import write_blocks
from motion.library import library_from_dataset
from motion.models import MODEL_BY_ID
from motion.models.datasets import load_dataset
from motion.settings import PREFERENCE_SAMPLE
from pipelines.definitions import model_assets
from tests.conftest import throwaway_resources

COPIES = 22  # 528 segments


@pytest.fixture(scope="module")
def blocks_x22(tmp_path_factory):
    folder = tmp_path_factory.mktemp("data") / "blocks_x22"
    write_blocks(folder, copies=COPIES)
    return folder


def groups(ids, labels, exemplars) -> dict[str, frozenset[str]]:
    """{exemplar id: its members' ids}."""
    return {
        ids[int(e)]: frozenset(i for i, label in zip(ids, labels, strict=True) if label == k)
        for k, e in enumerate(exemplars)
    }


def pipeline_ap(folder, tmp_path, monkeypatch):
    monkeypatch.setenv("MOTION_DATA_DIR", str(folder.parent))
    instance = dg.DagsterInstance.ephemeral()
    instance.add_dynamic_partitions("datasets", [folder.name])
    result = dg.materialize(
        [capture, segments, *model_assets(MODEL_BY_ID["dmp"])],
        selection=["capture", "segments", "dmp_models", "dmp_similarity", "ap_dmp"],
        partition_key=folder.name,
        resources=throwaway_resources(tmp_path),
        instance=instance,
    )
    assert result.success
    return result.output_for_node("ap_dmp"), result.output_for_node("segments")


@pytest.mark.parametrize("budget_gb", [None, 0.006])  # 0.006 GB: S fits, dense AP does not
def test_above_the_sample_size_the_library_groups_as_ap_dmp(
    blocks_x22, tmp_path, monkeypatch, budget_gb
):
    if budget_gb is not None:
        monkeypatch.setenv("MOTION_MEMORY_BUDGET_GB", str(budget_gb))
    ap, segmented = pipeline_ap(blocks_x22, tmp_path, monkeypatch)
    ids = [s.segment_id for s in segmented]
    assert len(ids) > PREFERENCE_SAMPLE
    engine = "dense" if budget_gb is None else "leveraged"
    assert ap.params["ap_engine"] == engine
    library = library_from_dataset(load_dataset(blocks_x22), "dmp")
    assert library.provenance["ap_engine"] == engine
    built = {entry.exemplar: frozenset(entry.members) for entry in library.entries}
    assert built == groups(ids, ap.labels, ap.exemplars)

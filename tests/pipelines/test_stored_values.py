"""A stored value this version cannot read (pickled by an older version, or cut short while
another process wrote it) never takes the other data sets' report down with it, and read on
its own it says which file and what to do."""

import dagster as dg
import pytest

from resources.stored_values import StoredValueError, StoredValues, UnreadableValue

datasets = dg.StaticPartitionsDefinition(["good", "old", "cut"])


@dg.asset(partitions_def=datasets)
def section(context: dg.AssetExecutionContext) -> dict:
    return {"dataset": context.partition_key}


@dg.asset(ins={"sections": dg.AssetIn("section", partition_mapping=dg.AllPartitionMapping())})
def report(sections) -> list:
    return sorted(
        (name, "unreadable" if isinstance(value, UnreadableValue) else value["dataset"])
        for name, value in sections.items()
    )


@dg.asset(partitions_def=datasets, ins={"section": dg.AssetIn("section")})
def one(section) -> str:
    return section["dataset"]


def _store_with_two_bad_values(tmp_path):
    resources = {"io_manager": StoredValues(base_dir=str(tmp_path))}
    for key in datasets.get_partition_keys():
        assert dg.materialize([section], partition_key=key, resources=resources).success
    # a pickle naming a module that no longer exists, and a file cut short
    (tmp_path / "section" / "old").write_bytes(b"cpipelines.results_report\nResultsSection\n.")
    good = (tmp_path / "section" / "good").read_bytes()
    (tmp_path / "section" / "cut").write_bytes(good[: len(good) // 2])
    return resources


def test_an_unreadable_partition_is_left_out_of_a_reader_of_all_partitions(tmp_path):
    resources = _store_with_two_bad_values(tmp_path)
    result = dg.materialize([section, report], selection=[report], resources=resources)
    assert result.success
    assert result.output_for_node("report") == [
        ("cut", "unreadable"),
        ("good", "good"),
        ("old", "unreadable"),
    ]


def test_an_unreadable_value_read_alone_names_the_file_and_the_fix(tmp_path):
    resources = _store_with_two_bad_values(tmp_path)
    with pytest.raises(StoredValueError) as error:
        dg.materialize([section, one], selection=[one], resources=resources, partition_key="old")
    message = str(error.value)
    assert str(tmp_path / "section" / "old") in message
    assert "No module named 'pipelines.results_report'" in message
    assert "Materialize that asset again" in message

"""A stored value this version cannot read (pickled by an older version, or cut short while
another process wrote it) never takes the other data sets' report down with it, and read on
its own it says which file and what to do."""

import errno
import gc
import pickle
import weakref

import dagster as dg
import numpy as np
import pandas as pd
import pytest
from upath import UPath

from resources.stored_values import (
    STORED_ONLY_TAG,
    StoredValueError,
    StoredValues,
    UnreadableValue,
    arrays_path,
    dump_value,
    load_value,
)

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


def test_big_arrays_are_kept_beside_the_pickle_and_memory_mapped_back(tmp_path):
    """A value with a big array: the array lies in <file>.arrays, not in the pickle, and
    comes back equal, of the same dtype, writable without touching the file; small arrays
    and the rest of the value stay in the pickle."""
    rng = np.random.default_rng(0)
    big = rng.normal(size=(400, 400))  # 1.2 MiB
    value = {"matrix": big, "small": np.arange(5), "frame": pd.DataFrame({"a": [1.5, 2.5]})}
    path = UPath(tmp_path / "value")
    dump_value(value, path)
    assert arrays_path(path).stat().st_size >= big.nbytes
    assert path.stat().st_size < 10_000
    back = load_value(path)
    np.testing.assert_array_equal(back["matrix"], big)
    assert back["matrix"].dtype == np.float64 and back["matrix"].flags.writeable
    assert not back["matrix"].flags.owndata  # a view of the mapped file, not a copy
    np.testing.assert_array_equal(back["small"], np.arange(5))
    pd.testing.assert_frame_equal(back["frame"], value["frame"])
    back["matrix"][0, 0] = 1e9  # copy on write: the stored file keeps its value
    assert load_value(path)["matrix"][0, 0] == big[0, 0]


def test_a_value_of_the_older_one_pickle_layout_still_reads(tmp_path):
    path = UPath(tmp_path / "old")
    with path.open("wb") as file:
        pickle.dump({"matrix": np.ones((600, 600))}, file, pickle.HIGHEST_PROTOCOL)
    np.testing.assert_array_equal(load_value(path)["matrix"], np.ones((600, 600)))


def test_a_missing_or_cut_arrays_file_is_an_unreadable_value_naming_it(tmp_path):
    resources = {"io_manager": StoredValues(base_dir=str(tmp_path))}

    @dg.asset(partitions_def=datasets, name="section")
    def big_section(context: dg.AssetExecutionContext) -> dict:
        return {"dataset": context.partition_key, "matrix": np.zeros((500, 500))}

    for key in datasets.get_partition_keys():
        assert dg.materialize([big_section], partition_key=key, resources=resources).success
    arrays_path(tmp_path / "section" / "old").unlink()
    cut = arrays_path(tmp_path / "section" / "cut")
    cut.write_bytes(cut.read_bytes()[:1000])
    result = dg.materialize([big_section, report], selection=[report], resources=resources)
    assert result.output_for_node("report") == [
        ("cut", "unreadable"),
        ("good", "good"),
        ("old", "unreadable"),
    ]
    with pytest.raises(StoredValueError, match="the file of its arrays is missing"):
        dg.materialize(
            [big_section, one], selection=[one], resources=resources, partition_key="old"
        )


def test_rewriting_a_value_leaves_a_reader_of_the_old_one_its_own_arrays(tmp_path):
    """Each write has its own arrays file: a reader of the previous value keeps reading the
    previous arrays (never the new ones by the old offsets), and only the newest file stays."""
    path = UPath(tmp_path / "value")
    first, second = np.full((400, 400), 1.0), np.full((500, 400), 2.0)
    dump_value({"matrix": first}, path)
    old = load_value(path)
    dump_value({"matrix": second}, path)
    np.testing.assert_array_equal(old["matrix"], first)  # mapped before the rewrite
    np.testing.assert_array_equal(load_value(path)["matrix"], second)
    assert [p.name for p in tmp_path.iterdir() if p.name != "value"] == [arrays_path(path).name]
    dump_value({"matrix": np.arange(3)}, path)  # no big array: no arrays file is left
    assert arrays_path(path) is None and sorted(p.name for p in tmp_path.iterdir()) == ["value"]


def test_a_full_disk_while_writing_leaves_the_previous_value_and_no_half_file(
    tmp_path, monkeypatch
):
    path = UPath(tmp_path / "value")
    dump_value({"matrix": np.full((400, 400), 1.0)}, path)
    before = sorted(p.name for p in tmp_path.iterdir())
    original = UPath.open

    def full_disk(self, mode="r", *args, **kwargs):
        if "w" in mode and ".partial-" in self.name:
            raise OSError(errno.ENOSPC, "No space left on device")
        return original(self, mode, *args, **kwargs)

    monkeypatch.setattr(type(path), "open", full_disk)
    with pytest.raises(OSError, match="No space left"):
        dump_value({"matrix": np.full((400, 400), 2.0)}, path)
    monkeypatch.undo()
    assert sorted(p.name for p in tmp_path.iterdir()) == before
    np.testing.assert_array_equal(load_value(path)["matrix"], np.full((400, 400), 1.0))


def _lineage_assets(folder):
    """source -> (interloper, which writes source's file as another run would) -> consumer."""

    @dg.asset
    def source() -> int:
        return 1

    @dg.asset(deps=[source])
    def interloper() -> int:
        dump_value(2, UPath(folder) / "source", writer="another-run")
        return 0

    @dg.asset(deps=[interloper])
    def consumer(source) -> int:
        return source

    return [source, interloper, consumer]


def test_a_step_refuses_an_input_another_run_wrote_after_this_run_did(tmp_path):
    """Two runs of one data set at once: an input this run materialized, overwritten since by
    another run, fails the consuming step in one line instead of being used silently."""
    assets = _lineage_assets(tmp_path)
    resources = {"io_manager": StoredValues(base_dir=str(tmp_path))}
    result = dg.materialize(assets, resources=resources, raise_on_error=False)
    assert not result.success
    failure = next(
        e for e in result.all_events if e.is_step_failure and e.step_key == "consumer"
    ).step_failure_data.error
    assert "source was written by run another-run after this run" in failure.message
    assert "another run of the same data set is going" in failure.message


def test_an_input_this_run_did_not_materialize_may_come_from_any_earlier_run(tmp_path):
    source, _, consumer = _lineage_assets(tmp_path)
    resources = {"io_manager": StoredValues(base_dir=str(tmp_path))}
    assert dg.materialize([source], resources=resources).success
    dump_value(5, UPath(tmp_path) / "source", writer="an-earlier-run")
    result = dg.materialize([source, consumer], selection=[consumer], resources=resources)
    assert result.output_for_node("consumer") == 5


@pytest.mark.parametrize("layout", ["one pickle", "header and body"])
def test_a_value_stored_before_the_rooms_of_motion_reads_from_the_moved_module(tmp_path, layout):
    """Issue 51 moved motion's modules into rooms: a value pickled when the standardiser was
    motion.trajectory.Standardiser reads back as motion.data.standardise's, in either layout."""
    from motion.data.standardise import Standardiser
    from resources.stored_values import _LAYOUT_WITH_WRITER, MOVED_MODULES

    value = Standardiser(mean=np.array([1.0, 2.0]), scale=np.array([0.5, 4.0]))
    now = pickle.dumps(value, protocol=0)
    assert b"cmotion.data.standardise\nStandardiser\n" in now  # protocol 0 names it as text
    before = now.replace(b"cmotion.data.standardise\n", b"cmotion.trajectory\n")
    path = UPath(tmp_path / "value")
    header = pickle.dumps((_LAYOUT_WITH_WRITER, None, [], None), protocol=5)
    path.write_bytes(before if layout == "one pickle" else header + before)
    with pytest.raises(ModuleNotFoundError):
        pickle.loads(before)  # what a plain unpickler makes of it
    back = load_value(path)
    assert type(back) is Standardiser
    np.testing.assert_array_equal(back.mean, value.mean)
    np.testing.assert_array_equal(back.scale, value.scale)
    assert MOVED_MODULES["motion.trajectory"] == "motion.data.standardise"


def test_every_moved_module_is_importable():
    import importlib

    from resources.stored_values import MOVED_MODULES

    for new in MOVED_MODULES.values():
        importlib.import_module(new)


_made: list = []  # weak references to what `matrix` returned, for `reader` to look at


@dg.asset
def matrix() -> np.ndarray:
    value = np.arange(1000.0)
    _made.append(weakref.ref(value))
    return value


@dg.asset(ins={"matrix": dg.AssetIn("matrix")})
def reader(matrix) -> bool:
    """Whether the array `matrix` returned was still alive (somebody holding it) while this
    later step ran on the stored copy."""
    gc.collect()
    return _made[-1]() is not None


@pytest.mark.parametrize("stored_only", [True, False])
def test_a_stored_only_run_holds_no_asset_value_once_stored(tmp_path, stored_only):
    """run_all's in-process runs (tagged STORED_ONLY_TAG) let go of each value once it is
    stored: execute_in_process would otherwise keep every asset's value until the run ends
    (every similarity matrix of the run, 7 GB at 10,008 segments). Untagged, the result
    keeps them, as Dagster's execute_in_process promises."""
    defs = dg.Definitions(
        assets=[matrix, reader],
        resources={"io_manager": StoredValues(base_dir=str(tmp_path / "storage"))},
    )
    tags = {STORED_ONLY_TAG: "true"} if stored_only else {}
    result = defs.resolve_implicit_global_asset_job_def().execute_in_process(tags=tags)
    assert result.success
    alive_later = load_value(UPath(tmp_path / "storage" / "reader"))
    assert alive_later is not stored_only
    assert np.array_equal(load_value(UPath(tmp_path / "storage" / "matrix")), np.arange(1000.0))
    if stored_only:
        with pytest.raises(dg.DagsterInvariantViolationError):
            result.output_for_node("matrix")
    else:
        assert np.array_equal(result.output_for_node("matrix"), np.arange(1000.0))

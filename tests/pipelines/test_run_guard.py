"""One run per data set at a time (resources/run_guard.py), on a real Dagster instance: the
later of two live runs of a data set is refused naming the earlier; a run whose process is gone
is failed, not waited for; other data sets do not count. (The same through real launches,
killed and refused: tests/servers/test_interrupted_runs.py.)"""

import os
import socket
import subprocess
import sys
import time

import dagster as dg
import pytest

from resources.run_guard import DataSetBusy, claim_data_set


@pytest.fixture
def instance():
    with dg.DagsterInstance.ephemeral() as instance:
        yield instance


def _started(instance, run_id: str, pid: int, partition: str = "blocks") -> None:
    tags = {
        "dagster/partition": partition,
        "motion.run_host": socket.gethostname(),
        "motion.run_pid": str(pid),
    }
    run = dg.DagsterRun(
        job_name="everything", run_id=run_id, tags=tags, status=dg.DagsterRunStatus.STARTED
    )
    instance.add_run(run)
    time.sleep(0.01)  # the runs' creation times tell which came first


def _a_gone_pid() -> int:
    done = subprocess.Popen([sys.executable, "-c", "pass"])
    done.wait()
    return done.pid


def test_the_later_of_two_live_runs_is_refused_naming_the_earlier(instance):
    _started(instance, "earlier", os.getpid())
    _started(instance, "later", os.getpid())
    with pytest.raises(DataSetBusy, match="data set 'blocks' is held by run earlier"):
        with claim_data_set(instance, "later"):
            pass
    with claim_data_set(instance, "earlier"):  # the earlier goes on
        pass
    assert instance.get_run_by_id("earlier").tags["motion.run_pid"] == str(os.getpid())


def test_a_run_whose_process_is_gone_is_failed_not_waited_for(instance):
    gone = _a_gone_pid()
    _started(instance, "killed", gone)
    _started(instance, "next", os.getpid())
    with claim_data_set(instance, "next"):
        pass
    assert instance.get_run_by_id("killed").status == dg.DagsterRunStatus.FAILURE
    said = [record.message for record in instance.all_logs("killed")]
    assert any(f"its process {gone} on" in message for message in said), said


def test_runs_of_other_data_sets_do_not_count(instance):
    _started(instance, "lasa run", os.getpid(), partition="lasa")
    _started(instance, "blocks run", os.getpid())
    with claim_data_set(instance, "blocks run"):
        pass
    assert instance.get_run_by_id("lasa run").status == dg.DagsterRunStatus.STARTED


def test_the_claim_is_atomic_between_processes(instance, tmp_path):
    """Issue 49: run_all checked before its run existed and never claimed, so a CLI run and
    run_all started together both passed. The data set's lock: while one process holds it, a
    claim from another process is refused in one line naming the holder, before any run of the
    other exists; once it is released (or its process dies), the next claim goes through."""
    from resources.run_guard import holding_data_set

    root = instance.root_directory
    ready, release = tmp_path / "ready", tmp_path / "release"
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import pathlib, time, dagster as dg\n"
            "from resources.run_guard import holding_data_set\n"
            f"instance = dg.DagsterInstance.local_temp({root!r})\n"
            "with holding_data_set(instance, 'blocks', 'a run_all run'):\n"
            f"    pathlib.Path({str(ready)!r}).touch()\n"
            f"    while not pathlib.Path({str(release)!r}).exists(): time.sleep(0.05)\n",
        ],
        cwd=os.path.dirname(os.path.dirname(os.path.dirname(__file__))),
    )
    try:
        deadline = time.monotonic() + 60
        while not ready.exists():
            assert holder.poll() is None and time.monotonic() < deadline
            time.sleep(0.05)
        _started(instance, "cli run", os.getpid())
        with pytest.raises(DataSetBusy) as refused:
            with claim_data_set(instance, "cli run"):
                pass
        text = str(refused.value)
        assert "held by a run_all run (process" in text and "\n" not in text
        with pytest.raises(DataSetBusy):
            with holding_data_set(instance, "blocks", "a second run_all"):
                pass
        with holding_data_set(instance, "lasa", "another data set"):  # not this data set's
            pass
    finally:
        release.touch()
        holder.wait(timeout=60)
    with claim_data_set(instance, "cli run"):  # released: free again
        pass

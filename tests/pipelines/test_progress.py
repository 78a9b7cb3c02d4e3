"""The progress lines of `make run` (pipelines/progress.py) read from a real run's event log:
assets done of those planned and the step running, as live lines redrawn in place on a
terminal, and as plain lines otherwise. The plain form of a whole `make run` is read in
test_end_to_end."""

import io

import dagster as dg

from assets_defs.capture import capture
from assets_defs.segments import segments
from pipelines.progress import ProgressLines, Status, status_of
from resources.mlflow_orphans import RUN_PID_TAG
from tests.conftest import throwaway_resources

PID = 4242  # the run's motion.run_pid tag: how run_all finds a child's run


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_a_runs_status_counts_its_planned_and_materialized_assets(tmp_path):
    instance = dg.DagsterInstance.ephemeral()
    instance.add_dynamic_partitions("datasets", ["blocks"])
    assert status_of(instance, PID) is None  # no run yet
    plain, terminal = io.StringIO(), Terminal()
    plain_lines, live_lines = ProgressLines(instance, plain), ProgressLines(instance, terminal)
    result = dg.materialize(
        [capture, segments],
        partition_key="blocks",
        instance=instance,
        resources=throwaway_resources(tmp_path),
        tags={RUN_PID_TAG: str(PID)},
    )
    assert result.success
    status = status_of(instance, PID)
    assert (status.done, status.planned, status.running) == (2, 2, ())
    assert status.line("blocks") == "progress blocks: 2/2 assets"

    plain_lines.show({"blocks": PID})
    assert plain.getvalue() == "progress blocks: 2/2 assets\n"
    plain_lines.show({"blocks": PID, "later": 1})
    assert plain.getvalue().splitlines()[-1] == "progress later: starting"
    # a run_all started after that run does not take it for its child's (a reused process id)
    later = io.StringIO()
    ProgressLines(instance, later).show({"blocks": PID})
    assert later.getvalue() == "progress blocks: starting\n"

    live_lines.show({"blocks": PID})
    live_lines.show({"blocks": PID})  # redrawn over the first
    assert terminal.getvalue().count("progress blocks: 2/2 assets\n") == 2
    assert "\x1b[1F\x1b[J" in terminal.getvalue()  # one line up, cleared
    live_lines.clear()
    assert terminal.getvalue().endswith("\x1b[1F\x1b[J") and live_lines.drawn == 0


def test_the_step_running_is_named():
    assert Status(3, 10, ("ap_dmp",)).line("lasa") == "progress lasa: 3/10 assets, running ap_dmp"

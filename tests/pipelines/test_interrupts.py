"""A Ctrl-C that Python drops (its handler ran inside a finalizer, where an exception is printed
and discarded) still stops the step at its next MLflow call and ends its MLflow run KILLED
(resources/interrupts.py). The drop is made certain here: ``signal.raise_signal`` runs the
handler at once, inside the ``__del__`` that sends it."""

import signal

import dagster as dg
import pytest
from mlflow.tracking import MlflowClient

from resources.interrupts import interrupted, raise_if_interrupted, remembered_interrupts
from resources.mlflow_tracking import MLflowTracking
from tests.conftest import mlflow_store

DROPPED = pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")


class SendsCtrlCWhenCollected:
    def __del__(self):
        signal.raise_signal(signal.SIGINT)


def raising(signo, frame):
    raise dg.DagsterExecutionInterruptedError()


@pytest.fixture
def raising_handler():
    previous = signal.signal(signal.SIGINT, raising)
    yield
    signal.signal(signal.SIGINT, previous)


@DROPPED
def test_a_dropped_interrupt_is_raised_again_and_forgotten_after_the_block(raising_handler):
    SendsCtrlCWhenCollected()  # outside a block: dropped, and nothing remembers it
    raise_if_interrupted()
    with remembered_interrupts():
        SendsCtrlCWhenCollected()
        assert interrupted()
        with pytest.raises(dg.DagsterExecutionInterruptedError):
            raise_if_interrupted()
        assert signal.getsignal(signal.SIGINT) is not raising  # wrapped inside the block
    assert not interrupted()
    assert signal.getsignal(signal.SIGINT) is raising  # and restored after it


@pytest.mark.parametrize("handler", [signal.SIG_IGN, lambda signo, frame: None])
def test_an_interrupt_ignored_or_deferred_by_its_handler_is_not_noted(handler):
    """Ignored, or left for later by a handler that returns (Dagster's between steps)."""
    previous = signal.signal(signal.SIGINT, handler)
    try:
        with remembered_interrupts():
            signal.raise_signal(signal.SIGINT)
            assert not interrupted()
    finally:
        signal.signal(signal.SIGINT, previous)


@DROPPED
def test_a_step_whose_ctrl_c_was_dropped_stops_at_its_next_mlflow_call(tmp_path):
    """In a real Dagster step (Dagster's own raising handler in force): the interrupt is
    dropped in a finalizer while the step works; the step's next MLflow call raises it, the
    step fails as interrupted and its MLflow run ends KILLED, its values not logged."""
    uri = mlflow_store(tmp_path)

    @dg.asset(partitions_def=dg.StaticPartitionsDefinition(["blocks"]))
    def clustering(context: dg.AssetExecutionContext, mlflow: MLflowTracking) -> None:
        with mlflow.nested_run(context, run_name="ap · dmp", tags={"algorithm": "ap"}) as run_id:
            SendsCtrlCWhenCollected()  # the work, during which Ctrl-C is pressed and lost
            context.log.info(f"carried on in run {run_id}")
            mlflow.log_values(run_id, params={"preference": -1.0}, metrics={"ari": 1.0})

    result = dg.materialize(
        [clustering],
        partition_key="blocks",
        resources={"mlflow": MLflowTracking(tracking_uri=uri)},
        raise_on_error=False,
    )
    assert not result.success
    [failure] = [e for e in result.all_events if e.event_type_value == "STEP_FAILURE"]
    assert "DagsterExecutionInterruptedError" in str(failure.event_specific_data.error)
    client = MlflowClient(tracking_uri=uri)
    experiment = client.get_experiment_by_name("motion-prototypes")
    [run] = client.search_runs([experiment.experiment_id], "tags.algorithm = 'ap'")
    assert run.info.status == "KILLED"
    assert run.data.metrics == {} and run.data.params == {}

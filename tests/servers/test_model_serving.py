"""The registered library behind `mlflow models serve` on 127.0.0.1 and `motion recognize
--library models:/...`: a pipeline run registers motion-blocks-dmp, the test serves it and POSTs
new recordings (blocks from the generator with another seed)."""

import json
import time
import urllib.error
import urllib.request

import dagster as dg
import pandas as pd
import pytest

from motion import blocks as blocks_generator
from motion.capture import write_dataset
from motion.serving import frame_table
from pipelines.definitions import ASSETS
from resources.ap_messages import APMessageStore
from resources.mlflow_tracking import MLflowTracking
from resources.stored_values import StoredValues
from tests.servers.processes import environment, free_port, run_command, server

SERVED = ("dmp", "dtw", "rocket")  # the paper's model, one beside it, the headline
LIBRARY_STEPS = ["capture", "segments"] + [
    f"{step}_{model}" if step.startswith(("ap", "generated", "motion")) else f"{model}_{step}"
    for model in SERVED
    for step in ("models", "similarity", "ap", "generated", "motion_library")
]


@pytest.fixture(scope="module")
def registered(tmp_path_factory):
    folder = tmp_path_factory.mktemp("serving")
    uri = f"sqlite:///{folder / 'mlflow.db'}"
    instance = dg.DagsterInstance.ephemeral()
    instance.add_dynamic_partitions("datasets", ["blocks"])
    result = dg.materialize(
        ASSETS,
        selection=LIBRARY_STEPS,
        partition_key="blocks",
        instance=instance,
        resources={
            "mlflow": MLflowTracking(tracking_uri=uri),
            "ap_messages": APMessageStore(base_dir=str(folder / "messages")),
            "io_manager": StoredValues(base_dir=str(folder / "storage")),
        },
    )
    assert result.success
    return folder, uri


def _truth(labels):
    return {label.recording_id: label.label for label in labels}


def test_motion_recognize_takes_a_models_uri(registered, tmp_path):
    folder, uri = registered
    recordings, labels = blocks_generator.generate(11)
    write_dataset(tmp_path / "new", recordings[:6], labels[:6])
    out = tmp_path / "out.csv"
    paths = sorted(str(p) for p in (tmp_path / "new" / "recordings").glob("*.csv"))
    done = run_command(
        [
            "motion",
            "recognize",
            "--library",
            "models:/motion-blocks-dmp/latest",
            "--output",
            str(out),
            *paths,
        ],
        environment(MLFLOW_TRACKING_URI=uri),
    )
    assert done.returncode == 0, done.stderr
    table = pd.read_csv(out)
    truth = _truth(labels)
    assert list(table["label"]) == [truth[r] for r in table["recording_id"]]
    assert not table["novel"].any()


def _refusal(port: int, frames: pd.DataFrame) -> str:
    """POST ``frames`` to the server, which must answer 400: the last line of its message
    (MLflow adds the frames of the error above the library's one line)."""
    request = urllib.request.Request(
        f"http://127.0.0.1:{port}/invocations",
        data=json.dumps({"dataframe_split": frames.to_dict(orient="split")}).encode(),
        headers={"Content-Type": "application/json"},
    )
    with pytest.raises(urllib.error.HTTPError) as error:
        urllib.request.urlopen(request, timeout=60)
    assert error.value.code == 400
    return json.loads(error.value.read())["message"].splitlines()[-1]


@pytest.mark.parametrize("model", SERVED)
def test_mlflow_models_serve_answers_a_real_request(registered, tmp_path, model):
    folder, uri = registered
    port = free_port()
    recordings, labels = blocks_generator.generate(12)
    body = json.dumps({"dataframe_split": frame_table(recordings).to_dict(orient="split")})
    # the README's command exactly, in a shell whose PATH has no .venv/bin
    command = ["make", "serve", f"SERVE_MODEL=motion-blocks-{model}", f"SERVE_PORT={port}"]
    bare = {k: v for k, v in environment(MLFLOW_TRACKING_URI=uri).items() if k != "VIRTUAL_ENV"}
    bare["PATH"] = "/usr/local/bin:/usr/bin:/bin"
    with server(command, tmp_path / "serve.log", bare, f"http://127.0.0.1:{port}/ping"):
        request = urllib.request.Request(
            f"http://127.0.0.1:{port}/invocations",
            data=body.encode(),
            headers={"Content-Type": "application/json"},
        )
        start = time.perf_counter()
        with urllib.request.urlopen(request, timeout=60) as response:
            answer = json.loads(response.read())
        seconds = time.perf_counter() - start
        # a frame the library refuses: HTTP 400 with the library's own one-line message
        broken = frame_table(recordings[:1])
        broken.loc[5, broken.columns[-1]] = None
        assert _refusal(port, broken) == "Error: recording rec01: frame 5 is not finite"
        # what the CLI refuses, the server refuses with its words (issue 37)
        still = frame_table(recordings[:1])
        still[list(recordings[0].channels)] = 0.25
        huge = frame_table(recordings[:1])
        huge[list(recordings[0].channels)] *= 1e300
        assert "above 1e+12 in magnitude" in _refusal(port, huge)
        assert "only one frame" in _refusal(port, frame_table(recordings[:1]).iloc[:1])
        assert "no motion found" in _refusal(port, still)
    table = pd.DataFrame(answer["predictions"])
    truth = _truth(labels)
    assert len(table) == len(recordings)
    assert list(table["label"]) == [truth[r] for r in table["recording_id"]]
    # new recordings of known motions: the DMP library flags none as novel; a DTW library,
    # whose clusters are tight (warping absorbs the timing), flagged 2 of 24 in CI
    assert table["novel"].mean() <= (0.0 if model == "dmp" else 0.1)
    print(f"{len(recordings)} recordings recognised through mlflow models serve in {seconds:.2f} s")

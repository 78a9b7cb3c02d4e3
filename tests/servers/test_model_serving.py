"""The registered library behind `mlflow models serve` on 127.0.0.1 and `motion recognize
--library models:/...`: a pipeline run registers motion-blocks-dmp (and the dtw and rocket
libraries), the tests serve it and POST new recordings (blocks from the generator with another
seed). Two server starts in all: one with low request limits shared by the answer and limit
tests, one with a one-second timeout; the dtw and rocket libraries go through MLflow's scoring
functions in process."""

import http.client
import json
import os
import re
import time
import urllib.error
import urllib.request
from pathlib import Path

import dagster as dg
import pandas as pd
import pytest

from motion.data import blocks as blocks_generator
from motion.data.writing import write_dataset
from motion.library.serving import frame_table
from pipelines.definitions import ASSETS
from resources.ap_messages import APMessageStore
from resources.mlflow_tracking import MLflowTracking
from resources.stored_values import StoredValues
from tests.conftest import mlflow_store
from tests.servers.processes import environment, free_port, run_command, server

SERVED = ("dmp", "dtw", "rocket")  # the paper's model, the headline, the rocket transform
LIBRARY_STEPS = ["capture", "segments"] + [
    f"{step}_{model}" if step.startswith(("ap", "generated", "motion")) else f"{model}_{step}"
    for model in SERVED
    for step in ("models", "similarity", "ap", "generated", "motion_library")
]


@pytest.fixture(scope="module")
def registered(tmp_path_factory):
    folder = tmp_path_factory.mktemp("serving")
    uri = mlflow_store(folder)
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


# the limits of the one `make serve` of motion-blocks-dmp that the request and limit tests share:
# above a request of 24 blocks recordings (about 2,000 frames), low enough to reach in a test
LIMIT_BYTES, LIMIT_FRAMES = 2_000_000, 5_000


@pytest.fixture(scope="module")
def served_dmp(registered, tmp_path_factory):
    """`make serve` of motion-blocks-dmp, the README's command exactly, in a shell whose PATH
    has no .venv/bin, with request limits low enough to reach: its port. One server start for
    the tests of its answers and of its limits."""
    _, uri = registered
    port = free_port()
    bare = {k: v for k, v in environment(MLFLOW_TRACKING_URI=uri).items() if k != "VIRTUAL_ENV"}
    bare["PATH"] = "/usr/local/bin:/usr/bin:/bin"
    bare["MOTION_SERVE_MAX_BYTES"] = str(LIMIT_BYTES)
    bare["MOTION_SERVE_MAX_FRAMES"] = str(LIMIT_FRAMES)
    command = ["make", "serve", "SERVE_MODEL=motion-blocks-dmp", f"SERVE_PORT={port}"]
    log = tmp_path_factory.mktemp("serve") / "serve.log"
    with server(command, log, bare, f"http://127.0.0.1:{port}/ping"):
        yield port


def test_mlflow_models_serve_answers_a_real_request(served_dmp):
    port = served_dmp
    recordings, labels = blocks_generator.generate(12)
    body = json.dumps({"dataframe_split": frame_table(recordings).to_dict(orient="split")})
    request = urllib.request.Request(
        f"http://127.0.0.1:{port}/invocations",
        data=body.encode(),
        headers={"Content-Type": "application/json"},
    )
    start = time.perf_counter()
    with urllib.request.urlopen(request, timeout=60) as response:
        answer = _strict_json(response.read())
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
    _check_answer(answer, recordings, labels, "dmp")
    print(f"{len(recordings)} recordings recognised through mlflow models serve in {seconds:.2f} s")


def _check_answer(answer: dict, recordings, labels, model: str) -> None:
    """One row per recording, each its true motion; new recordings of known motions: the DMP
    library flags none as novel; a DTW library, whose clusters are tight (warping absorbs the
    timing), flagged 2 of 24 in CI."""
    table = pd.DataFrame(answer["predictions"])
    truth = _truth(labels)
    assert len(table) == len(recordings)
    assert list(table["label"]) == [truth[r] for r in table["recording_id"]]
    assert table["novel"].mean() <= (0.0 if model == "dmp" else 0.1)


@pytest.mark.parametrize("model", [m for m in SERVED if m != "dmp"])
def test_the_other_registered_libraries_answer_as_the_server_would(registered, model):
    """The dtw and rocket libraries as `make serve` runs them, without a server start each:
    the registered pyfunc loaded from the registry and the request answered by MLflow's own
    scoring-server handler (`invocations`: parsing, predicting, strict JSON)."""
    import mlflow
    from mlflow.pyfunc import scoring_server

    _, uri = registered
    mlflow.set_tracking_uri(uri)
    loaded = mlflow.pyfunc.load_model(f"models:/motion-blocks-{model}/latest")
    recordings, labels = blocks_generator.generate(12)
    body = json.dumps({"dataframe_split": frame_table(recordings).to_dict(orient="split")})
    schema = loaded.metadata.get_input_schema()
    answer = scoring_server.invocations(body, "application/json", loaded, schema)
    assert answer.status == 200, answer.response
    _check_answer(_strict_json(answer.response.encode()), recordings, labels, model)


def _post(port: int, body: bytes, headers: dict[str, str]) -> tuple[int, dict]:
    """POST ``body`` to /invocations: (status, the answer's JSON, parsed strictly)."""
    request = urllib.request.Request(
        f"http://127.0.0.1:{port}/invocations", data=body, headers=headers
    )
    try:
        with urllib.request.urlopen(request, timeout=120) as response:
            return response.status, _strict_json(response.read())
    except urllib.error.HTTPError as error:
        return error.code, _strict_json(error.read())


def _strict_json(text: bytes):
    def refuse(constant):
        raise ValueError(f"{constant} is not JSON")

    return json.loads(text, parse_constant=refuse)


def _large_request(recordings, n_frames: int) -> bytes:
    """A dataframe_split body of at least ``n_frames`` frames: ``recordings`` repeated under
    other ids."""
    table = frame_table(recordings)
    copies = []
    for copy in range(-(-n_frames // len(table))):
        renamed = table.copy()
        renamed["recording_id"] = renamed["recording_id"] + f"-{copy}"
        copies.append(renamed)
    frames = pd.concat(copies, ignore_index=True)
    return json.dumps({"dataframe_split": frames.to_dict(orient="split")}).encode()


def _group_cpu_seconds(group: int) -> float:
    """User + system CPU seconds of the live processes of process group ``group``."""
    total = 0
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[2]) == group:  # fields after the name: state, ppid, pgrp, ...
            total += int(fields[11]) + int(fields[12])  # utime, stime (clock ticks)
    return total / os.sysconf("SC_CLK_TCK")


def test_the_server_refuses_a_request_too_large_or_untyped(served_dmp):
    """Issue 37: a byte limit (413 before the body is read), a frame limit (413), an empty
    Content-Type (415, not MLflow's 500), each one line."""
    port = served_dmp
    recordings, _ = blocks_generator.generate(12)
    # a Content-Length above the limit: answered before a byte of the body is sent
    connection = http.client.HTTPConnection("127.0.0.1", port, timeout=30)
    connection.putrequest("POST", "/invocations")
    connection.putheader("Content-Type", "application/json")
    connection.putheader("Content-Length", str(50 * 2**20))
    connection.endheaders()
    answer = connection.getresponse()
    assert answer.status == 413
    message = _strict_json(answer.read())["message"]
    assert f"52,428,800 bytes, above the limit of {LIMIT_BYTES:,}" in message
    assert "\n" not in message
    connection.close()
    # a body without a Content-Length (chunked) that grows past the limit
    chunks = (b"x" * 100_000 for _ in range(30))
    connection = http.client.HTTPConnection("127.0.0.1", port, timeout=30)
    try:
        connection.request(
            "POST",
            "/invocations",
            body=chunks,
            headers={"Content-Type": "application/json"},
            encode_chunked=True,
        )
    except (BrokenPipeError, ConnectionResetError):
        pass  # the server answered and closed while the rest was still being sent
    answer = connection.getresponse()
    assert answer.status == 413
    assert f"more than {LIMIT_BYTES:,} bytes" in _strict_json(answer.read())["message"]
    connection.close()
    # more frames than the limit, in fewer bytes than its limit
    status, answer = _post(
        port,
        _large_request(recordings[:2], LIMIT_FRAMES + 1),
        {"Content-Type": "application/json"},
    )
    assert status == 413, answer
    assert f"above the limit of {LIMIT_FRAMES:,} (MOTION_SERVE_MAX_FRAMES)" in answer["message"]
    # an empty Content-Type: MLflow alone answers 500
    status, answer = _post(port, b"{}", {"Content-Type": ""})
    assert status == 415
    assert answer["message"].startswith("the request has no Content-Type")
    # a request within the limits is answered, in strict JSON
    status, answer = _post(
        port, _large_request(recordings[:2], 10), {"Content-Type": "application/json"}
    )
    assert status == 200
    assert len(answer["predictions"]) == 2


def test_the_server_stops_recognising_at_its_timeout(registered, tmp_path):
    """Issue 37: a request the client gets a 504 for does not keep the server busy: its
    recognition stops at the next segment and says so in the server's log."""
    folder, uri = registered
    port = free_port()
    recordings, _ = blocks_generator.generate(12)
    body = _large_request(recordings, 150_000)  # about 4 s of recognition, more of parsing
    env = environment(MLFLOW_TRACKING_URI=uri, MLFLOW_SCORING_SERVER_REQUEST_TIMEOUT="1")
    command = ["make", "serve", "SERVE_MODEL=motion-blocks-dmp", f"SERVE_PORT={port}"]
    log = tmp_path / "serve.log"
    with server(command, log, env, f"http://127.0.0.1:{port}/ping") as process:
        status, answer = _post(port, body, {"Content-Type": "application/json"})
        assert status == 504
        assert answer["message"].startswith("the request took longer than the server's timeout")
        timed_out = time.monotonic()
        # wait until the server is idle: under 0.1 s of CPU in a second
        before = _group_cpu_seconds(process.pid)
        while True:
            time.sleep(1.0)
            now = _group_cpu_seconds(process.pid)
            if now - before < 0.1:
                break
            before = now
            assert time.monotonic() - timed_out < 60, "the server is still busy after 60 s"
        busy = time.monotonic() - timed_out
        stopped = [line for line in log.read_text().splitlines() if "stopped at" in line]
        assert stopped, log.read_text()[-3000:]
        done, total = re.search(r"(\d+) of (\d+) recording", stopped[0]).groups()
        assert int(done) < int(total)
    print(f"server idle {busy:.1f} s after its 504; {stopped[0]}")


def test_the_served_models_deadline_runs_from_the_requests_arrival(blocks, monkeypatch):
    """Under make serve the wrapper records when a request arrived, and the model's deadline
    runs from then (MLflow parses and checks the payload before the model sees it): a request
    that arrived a timeout ago stops after its first segment; one that just arrived, or whose
    arrival is unknown (plain mlflow models serve), is recognised."""
    import contextvars

    from mlflow.exceptions import MlflowException

    from motion.library import library_from_dataset
    from motion.library.serving import REQUEST_ARRIVED, LibraryPredictor
    from resources.served_library import ServedLibrary

    monkeypatch.setenv("_MLFLOW_IS_IN_SERVING_ENVIRONMENT", "true")
    monkeypatch.setenv("MLFLOW_SCORING_SERVER_REQUEST_TIMEOUT", "60")
    served = ServedLibrary(LibraryPredictor(library_from_dataset(blocks, "dmp")))
    frames = frame_table(blocks.recordings[:3])

    def arrived(seconds_ago):
        context = contextvars.copy_context()
        if seconds_ago is not None:
            context.run(REQUEST_ARRIVED.set, time.monotonic() - seconds_ago)
        return context

    with pytest.raises(MlflowException, match=r"after 1 segment\(s\), 1 of 3 recording"):
        arrived(61).run(served.predict, frames)
    assert len(arrived(0).run(served.predict, frames)) == 3
    assert len(arrived(None).run(served.predict, frames)) == 3

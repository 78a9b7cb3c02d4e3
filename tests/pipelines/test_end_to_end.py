"""The documented main command, run as a user runs it: `make run`, against throw-away Dagster
and MLflow stores. The README's other command line, `dagster job execute -j everything`, is
tested on Dask workers in tests/servers/test_dask.py (one whole run instead of two)."""

import os
import re
import shutil

import pytest

from tests.conftest import CLUSTERING_ALGORITHMS, PROJECT_DIR, mlflow_store, nested_runs
from tests.servers.processes import run_command

VENV_BIN = PROJECT_DIR / ".venv" / "bin"


@pytest.fixture
def isolated_env(tmp_path):
    home = tmp_path / "dagster_home"
    home.mkdir()
    uri = mlflow_store(tmp_path)
    env = {
        **os.environ,
        "DAGSTER_HOME": str(home),
        "MLFLOW_TRACKING_URI": uri,
        "PATH": f"{VENV_BIN}:{os.environ['PATH']}",
    }
    return env, uri


def test_make_run_prints_the_tables_and_sums_up_the_failures(isolated_env, tmp_path, blocks_path):
    """`make run MODELS=dmp,hmm` (the paper's two models; the whole graph runs in process in
    test_pipeline_blocks) on two data sets, blocks and a broken copy: each in its own process
    at once, blocks' comparison tables and MLflow runs of those two models only, the broken
    one's cause named at the end (exit 1, the only failure), and docs/results.md written once,
    after both, with blocks and the models that ran."""
    env, uri = isolated_env
    data_root = tmp_path / "data"
    shutil.copytree(blocks_path, data_root / "blocks")
    shutil.copytree(blocks_path, data_root / "broken")
    bad = data_root / "broken" / "recordings" / "rec02.csv"
    lines = bad.read_text().splitlines()
    lines[3] = ",".join(["oops"] * len(lines[3].split(",")))
    bad.write_text("\n".join(lines) + "\n")
    docs = tmp_path / "docs"
    env = {**env, "MOTION_DATA_DIR": str(data_root), "MOTION_DOCS_DIR": str(docs)}
    done = run_command(["make", "run", "NATOPS=", "MODELS=dmp,hmm"], env)
    output = done.stdout + done.stderr
    assert done.returncode != 0, output[-3000:]
    assert "blocks, broken: 2 data sets at once" in done.stdout or (
        "broken, blocks: 2 data sets at once" in done.stdout
    )
    assert "blocks · DMP models" in done.stdout and "blocks · HMM models" in done.stdout
    assert "models dmp, hmm (--models)" in done.stdout and "ROCKET models" not in done.stdout
    # its progress while it ran, in the plain form of a pipe: assets done of those planned
    progress = re.findall(r"^progress blocks: (\d+)/(\d+) assets", done.stdout, re.MULTILINE)
    assert progress, done.stdout[:3000]
    assert all(0 <= int(k) <= int(n) > 0 for k, n in progress)  # n of n: done, not yet exited
    table_lines = [line for line in done.stdout.splitlines() if line.startswith("| ")]
    rows = {line.split("|")[1].strip(): line for line in table_lines}
    for algorithm in CLUSTERING_ALGORITHMS:
        assert algorithm in rows
    assert "AP at the median preference" in done.stdout
    summary = done.stdout[done.stdout.rindex("step(s) failed") :]
    assert "FAILED broken · capture:" in summary and "rec02.csv" in summary
    assert "FAILED blocks" not in done.stdout
    home = tmp_path / "dagster_home"
    assert "ap_dmp" in (home / "logs" / "run_all-blocks.log").read_text()
    report = (docs / "results.md").read_text()
    assert "## blocks" in report
    assert "Motion models in this run: dmp, hmm (left out: trajectory, dtw, rocket" in report
    runs = nested_runs(uri)
    assert set(runs["tags.dataset"]) == {"blocks"}
    assert set(runs["tags.model"].dropna()) == {"dmp", "hmm", "consensus"}
    # the models' consensus combines the run's two models only
    assert list(runs.loc[runs["tags.model"] == "consensus", "tags.models"]) == ["dmp, hmm"]
    assert set(runs["tags.algorithm"]) >= {"ap", "kmeans", "kmedoids", "hac-ward"}

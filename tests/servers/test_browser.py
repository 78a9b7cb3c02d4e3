"""The UIs in a real browser: `dagster dev` (webserver + daemon) on 127.0.0.1, a
materialization of `blocks` launched through the webserver's GraphQL API, then the asset graph
in headless Chromium; and the MLflow UI's comparison of the `blocks` runs. Screenshots go to
tests/artifacts/ (git-ignored) so that CI keeps them."""

import json
import shutil
import time
import urllib.request

import pytest
from mlflow.tracking import MlflowClient
from playwright.sync_api import sync_playwright

from tests.conftest import PROJECT_DIR
from tests.servers.processes import environment, free_port, mlflow_server, server

ARTIFACTS = PROJECT_DIR / "tests" / "artifacts"
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage"]
STAGE_ASSETS = ["capture", "segments", "dmp_models", "dmp_similarity", "ap_dmp"]
BASELINE_ASSETS = [
    "hac_single_dmp",
    "hac_complete_dmp",
    "hac_average_dmp",
    "hac_ward_dmp",
    "kmeans_dmp",
    "kmedoids_dmp",
]

LAUNCH = """
mutation Launch($params: ExecutionParams!) {
  launchRun(executionParams: $params) {
    __typename
    ... on LaunchRunSuccess { run { runId } }
    ... on PythonError { message }
    ... on InvalidSubsetError { message }
    ... on RunConfigValidationInvalid { errors { message } }
  }
}
"""
STATUS = """
query Status($runId: ID!) {
  runOrError(runId: $runId) { __typename ... on Run { status } }
}
"""


def graphql(url: str, query: str, variables: dict) -> dict:
    request = urllib.request.Request(
        f"{url}/graphql",
        data=json.dumps({"query": query, "variables": variables}).encode(),
        headers={"Content-Type": "application/json"},
    )
    with urllib.request.urlopen(request, timeout=60) as response:
        answer = json.load(response)
    assert "errors" not in answer, answer
    return answer["data"]


@pytest.fixture(scope="module")
def stack(tmp_path_factory, blocks_path):
    """dagster dev and an mlflow server, with a data root holding blocks only."""
    folder = tmp_path_factory.mktemp("browser")
    shutil.copytree(blocks_path, folder / "data" / "blocks")
    (folder / "home").mkdir()
    ARTIFACTS.mkdir(exist_ok=True)
    with mlflow_server(folder) as mlflow_url:
        port = free_port()
        env = environment(
            DAGSTER_HOME=str(folder / "home"),
            MOTION_DATA_DIR=str(folder / "data"),
            MLFLOW_TRACKING_URI=mlflow_url,
        )
        command = ["dagster", "dev", "-w", "workspace.yaml", "-h", "127.0.0.1", "-p", str(port)]
        url = f"http://127.0.0.1:{port}"
        with server(command, folder / "dagster-dev.log", env, f"{url}/server_info", timeout=180):
            yield {"dagster": url, "mlflow": mlflow_url, "log": folder / "dagster-dev.log"}


@pytest.fixture(scope="module")
def launched_run(stack):
    """A run of every asset for partition blocks, launched through the webserver."""
    params = {
        "selector": {
            "repositoryLocationName": "motion_prototypes",
            "repositoryName": "__repository__",
            "jobName": "everything",
        },
        "executionMetadata": {"tags": [{"key": "dagster/partition", "value": "blocks"}]},
    }
    answer = graphql(stack["dagster"], LAUNCH, {"params": params})["launchRun"]
    assert answer["__typename"] == "LaunchRunSuccess", answer
    run_id = answer["run"]["runId"]
    deadline = time.monotonic() + 900
    status = None
    while time.monotonic() < deadline:
        status = graphql(stack["dagster"], STATUS, {"runId": run_id})["runOrError"]["status"]
        if status in ("SUCCESS", "FAILURE", "CANCELED"):
            break
        time.sleep(3)
    assert status == "SUCCESS", stack["log"].read_text()[-5000:]
    return run_id


@pytest.fixture(scope="module")
def browser():
    with sync_playwright() as playwright:
        chromium = playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        yield chromium
        chromium.close()


def test_asset_graph_shows_the_stages_and_the_baselines(stack, launched_run, browser):
    width, height = 2000, 2400
    page = browser.new_page(viewport={"width": width, "height": height})
    # the DMP group's lineage: its stages and baselines, with capture and segments upstream
    page.goto(
        f"{stack['dagster']}/locations/motion_prototypes/asset-groups/dmp",
        wait_until="networkidle",
    )
    skip = page.get_by_role("button", name="Skip")  # the first-visit newsletter dialog
    if skip.count():
        skip.first.click()
    page.get_by_text("ap_dmp", exact=True).first.wait_for(timeout=60_000)
    zoom_out = page.locator('button:has([aria-label="zoom_out"])')
    for _ in range(8):  # the graph opens at 100 %; zoom out until every node is on screen
        zoom_out.click()
        page.wait_for_timeout(250)
    page.wait_for_timeout(1500)
    page.screenshot(path=str(ARTIFACTS / "dagster-asset-graph.png"))
    for name in STAGE_ASSETS + BASELINE_ASSETS:
        box = page.get_by_text(name, exact=True).first.bounding_box()
        assert box is not None, f"{name} is not drawn"
        assert 0 <= box["x"] < width and 0 <= box["y"] < height, f"{name} is off screen: {box}"
    page.goto(f"{stack['dagster']}/runs/{launched_run}", wait_until="load")
    page.get_by_text("Success", exact=False).first.wait_for(timeout=60_000)
    page.screenshot(path=str(ARTIFACTS / "dagster-run.png"))


def test_mlflow_compares_the_blocks_runs(stack, launched_run, browser):
    client = MlflowClient(tracking_uri=stack["mlflow"])
    experiment = client.get_experiment_by_name("motion-prototypes")
    runs = client.search_runs(
        [experiment.experiment_id],
        "tags.dataset = 'blocks' and tags.model = 'dmp'",
        max_results=1000,
    )
    clusterings = [
        r
        for r in runs
        if r.data.tags.get("algorithm") in ("ap", "kmeans", "hac-ward")
        and "experiment" not in r.data.tags
    ]
    assert len(clusterings) == 3
    ids = json.dumps([r.info.run_id for r in clusterings])
    url = (
        f"{stack['mlflow']}/#/compare-runs?runs={ids}"
        f"&experiments={json.dumps([experiment.experiment_id])}"
    )
    page = browser.new_page(viewport={"width": 1800, "height": 1200})
    page.goto(url, wait_until="load")  # the MLflow UI keeps polling: no network idle
    page.get_by_text("Comparing 3 Runs", exact=False).first.wait_for(timeout=60_000)
    page.get_by_text("ap · dmp", exact=True).first.wait_for(timeout=60_000)
    page.wait_for_timeout(2000)  # the parallel-coordinates plot draws after the table
    page.screenshot(path=str(ARTIFACTS / "mlflow-compare-runs.png"), full_page=True)
    text = page.inner_text("body")
    for run in clusterings:
        assert run.info.run_name in text

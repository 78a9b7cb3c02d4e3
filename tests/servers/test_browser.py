"""The UIs in a real browser, and the sensor in the real daemon: `make ui` (`dagster dev`:
webserver + daemon) on 127.0.0.1 with an empty data root and the sensor switched on with the
CLI; a data-set folder appears, the daemon's sensor registers it and its run of every asset
succeeds; a run launched through the webserver's GraphQL API (as the UI's buttons do) succeeds
too. Then the asset graph in headless Chromium, and the MLflow UI's comparison of the `blocks`
runs. Screenshots go to tests/artifacts/ (git-ignored) so that CI keeps them.

The sensor's run is the one whole run of this file: `make ui` starts the same `dagster-daemon`
a deployment runs (one whole run fewer in CI than a daemon of its own). The data set's
dataset.toml chooses the paper's two models (`models = ["dmp", "hmm"]`), which the sensor's
run request honours; the whole graph runs in process in test_pipeline_blocks."""

import json
import shutil

import pytest
from dagster import DagsterInstance, DagsterRunStatus, RunsFilter
from mlflow.tracking import MlflowClient
from playwright.sync_api import sync_playwright

from motion.baselines.registry import baselines_for
from resources.mlflow_search import runs_page
from tests.conftest import PROJECT_DIR
from tests.servers.processes import (
    RUN_DEADLINE,
    SERVER_DEADLINE,
    environment,
    free_port,
    launch_everything,
    mlflow_server,
    run_command,
    server,
    wait_for_run,
    wait_until,
)

ARTIFACTS = PROJECT_DIR / "tests" / "artifacts"
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage"]
MODELS = ["dmp", "hmm"]  # the data set's choice of models (the paper's two)
STAGE_ASSETS = ["capture", "segments", "dmp_models", "dmp_similarity", "ap_dmp"]
# every baseline of the DMP branch, from the algorithm registry
BASELINE_ASSETS = [f"{baseline.stem}_dmp" for baseline in baselines_for(has_features=True)]

UI_DEADLINE_MS = 3 * 60 * 1000  # a page element showing up (the machine may be busy)
# the lineage canvas starts right of the navigation and below the header and search bar: a node
# above or left of these is drawn but hidden behind them
GRAPH_LEFT, GRAPH_TOP = 250, 170


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    """dagster dev and an mlflow server, with an empty data root and the sensor switched on."""
    folder = tmp_path_factory.mktemp("browser")
    (folder / "data").mkdir()
    (folder / "home").mkdir()
    ARTIFACTS.mkdir(exist_ok=True)
    with mlflow_server(folder) as mlflow_url:
        port = free_port()
        env = environment(
            DAGSTER_HOME=str(folder / "home"),
            MOTION_DATA_DIR=str(folder / "data"),
            MLFLOW_TRACKING_URI=mlflow_url,
            MOTION_SENSOR_INTERVAL="5",
        )
        # the README's command: `make ui` (its own dagster.yaml in the fresh DAGSTER_HOME)
        command = ["make", "--no-print-directory", "ui", f"UI_PORT={port}"]
        url = f"http://127.0.0.1:{port}"
        log = folder / "dagster-dev.log"
        with server(command, log, env, f"{url}/server_info"):
            started = run_command(
                ["dagster", "sensor", "start", "dataset_sensor", "-w", "workspace.yaml"], env,
                deadline=SERVER_DEADLINE,
            )  # fmt: skip
            assert started.returncode == 0, started.stderr[-3000:]
            yield {
                "dagster": url,
                "mlflow": mlflow_url,
                "log": log,
                "data": folder / "data",
                "home": folder / "home",
            }


@pytest.fixture(scope="module")
def sensor_runs(stack, blocks_path):
    """The daemon's sensor sees `blocks` appear in the data root and runs every asset for it:
    (the finished runs for partition blocks, the registered partitions)."""
    # the daemon's sensor has evaluated the empty root (its first tick ended with nothing to
    # run), so that the folder below is new to it
    wait_until(
        lambda: (
            "Sensor dataset_sensor skipped: Sensor function returned an empty result"
            in stack["log"].read_text()
        ),
        SERVER_DEADLINE,
        "a first tick of dataset_sensor in the log of make ui",
    )
    shutil.copytree(blocks_path, stack["data"] / "blocks")
    toml = stack["data"] / "blocks" / "dataset.toml"
    toml.write_text(f"models = {json.dumps(MODELS)}\n" + toml.read_text())
    with DagsterInstance.from_config(str(stack["home"])) as instance:

        def finished_runs():
            runs = instance.get_runs(RunsFilter(tags={"dagster/partition": "blocks"}))
            return runs if runs and runs[0].is_finished else None

        runs = wait_until(finished_runs, RUN_DEADLINE, "the sensor's run for blocks", 3)
        return runs, instance.get_dynamic_partitions("datasets")


@pytest.fixture(scope="module")
def launched_run(sensor_runs):
    """The sensor's run of every asset for blocks, once it has succeeded."""
    runs, _ = sensor_runs
    assert runs[0].status == DagsterRunStatus.SUCCESS, runs[0].run_id
    return runs[0].run_id


def test_the_sensor_registers_the_new_folder_and_its_run_succeeds(stack, sensor_runs):
    runs, partitions = sensor_runs
    log = stack["log"].read_text()[-3000:]
    assert partitions == ["blocks"]
    assert len(runs) == 1, log
    run = runs[0]
    assert run.status == DagsterRunStatus.SUCCESS, log
    assert run.tags["motion.reason"] == "new data set"
    assert run.tags["dagster/sensor_name"] == "dataset_sensor"
    assert run.job_name == "everything"
    assert run.tags["motion.models"] == ",".join(MODELS)
    chosen = {key.to_user_string() for key in run.asset_selection}
    assert {"ap_dmp", "ap_hmm", "results"} <= chosen and "ap_rocket" not in chosen


def test_a_run_launched_through_the_webserver_succeeds(stack, launched_run):
    """What the UI's *Materialize selected* sends (a whole run is the sensor's, above)."""
    run_id = launch_everything(stack["dagster"], "blocks", assets=["capture", "segments"])
    assert wait_for_run(stack["dagster"], run_id) == "SUCCESS", stack["log"].read_text()[-5000:]


@pytest.fixture(scope="module")
def browser():
    with sync_playwright() as playwright:
        chromium = playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        yield chromium
        chromium.close()


def test_make_ui_starts_without_notices(stack, launched_run):
    """No "no dagster.yaml" warning, telemetry banner or `dg dev` notice on `make ui`."""
    log = stack["log"].read_text()
    assert "Serving dagster-webserver" in log
    for notice in ("No dagster instance configuration file", "Telemetry", "Use 'dg dev'"):
        assert notice not in log, f"{notice!r} in the log of make ui"


def test_asset_graph_shows_the_stages_and_the_baselines(stack, launched_run, browser):
    width, height = 2000, 2400
    page = browser.new_page(viewport={"width": width, "height": height})
    # the DMP group's lineage: its stages and baselines, with capture and segments upstream
    page.goto(
        f"{stack['dagster']}/locations/motion_prototypes/asset-groups/dmp",
        wait_until="networkidle",
    )
    page.get_by_text("ap_dmp", exact=True).first.wait_for(timeout=UI_DEADLINE_MS)
    # the first visit of a fresh instance: no "Join the Dagster community" dialog over the page
    # (deploy/dagster.yaml turns Dagster's new-user experience off)
    assert page.get_by_role("button", name="Skip").count() == 0
    zoom_out = page.locator('button:has([aria-label="zoom_out"])')

    def off_screen() -> list[str]:
        """The stage and baseline nodes not drawn inside the viewport (yet)."""
        missing = []
        for name in STAGE_ASSETS + BASELINE_ASSETS:
            node = page.get_by_text(name, exact=True)
            box = node.first.bounding_box() if node.count() else None  # not drawn: no element
            if box is None or not (
                GRAPH_LEFT <= box["x"] < width - box["width"]
                and GRAPH_TOP <= box["y"] < height - box["height"]
            ):
                missing.append(name)
        return missing

    def settled_box(name: str) -> dict:
        """The node's bounding box once it stops moving (zooming animates)."""
        last = [None]

        def same_as_last_poll():
            box = page.get_by_text(name, exact=True).first.bounding_box()
            steady, last[0] = box is not None and box == last[0], box
            return box if steady else None

        return wait_until(same_as_last_poll, 30, f"{name} to stop moving", 0.1)

    # the graph opens at 100 %: zoom out, step by step, until every node is on screen
    for _ in range(12):
        before = settled_box("ap_dmp")
        if not off_screen():
            break
        zoom_out.click()
        wait_until(lambda b=before: settled_box("ap_dmp") != b, 30, "the zoom to take effect")
    assert not off_screen(), f"nodes outside the viewport: {off_screen()}"
    page.screenshot(path=str(ARTIFACTS / "dagster-asset-graph.png"))
    page.goto(f"{stack['dagster']}/runs/{launched_run}", wait_until="load")
    page.get_by_text("Success", exact=False).first.wait_for(timeout=UI_DEADLINE_MS)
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
    page.get_by_text("Comparing 3 Runs", exact=False).first.wait_for(timeout=UI_DEADLINE_MS)
    page.get_by_text("ap · dmp", exact=True).first.wait_for(timeout=UI_DEADLINE_MS)
    # the parallel-coordinates plot draws after the table
    page.locator(".js-plotly-plot, canvas, svg.main-svg").first.wait_for(timeout=UI_DEADLINE_MS)
    page.screenshot(path=str(ARTIFACTS / "mlflow-compare-runs.png"), full_page=True)
    text = page.inner_text("body")
    for run in clusterings:
        assert run.info.run_name in text
    # the plot opens on ARI: the first metric the runs share is the one MLflow draws
    axis_titles = page.locator(".js-plotly-plot text.axis-title").all_text_contents()
    assert "ari" in axis_titles, axis_titles


def _loaded_images(page, source_part: str) -> list[int]:
    """The natural widths of the page's images whose address contains ``source_part`` (0 for
    one that failed to load)."""
    return page.eval_on_selector_all(
        f'img[src*="{source_part}"]', "images => images.map(i => i.complete ? i.naturalWidth : -1)"
    )


def test_the_asset_page_shows_its_plot_and_every_data_set(stack, launched_run, browser):
    """A clustering's plot on its own asset page (loaded from the MLflow server, not behind
    "[Show Markdown]"); the report asset shows the data sets side by side."""
    page = browser.new_page(viewport={"width": 1600, "height": 2400})
    page.goto(f"{stack['dagster']}/assets/ap_dmp?partition=blocks", wait_until="load")
    page.get_by_text("clusters_plot", exact=True).first.wait_for(timeout=UI_DEADLINE_MS)

    def all_loaded():
        widths = _loaded_images(page, "get-artifact")
        return widths if widths and min(widths) > 0 else None

    widths = wait_until(all_loaded, 60, "the plots to load from MLflow", 0.5)
    assert len(widths) >= 3  # the clusters, the confusion matrix and the map of the segments
    page.get_by_text("segment_map", exact=True).first.wait_for(timeout=UI_DEADLINE_MS)
    page.screenshot(path=str(ARTIFACTS / "dagster-asset-plot.png"), full_page=True)
    page.goto(f"{stack['dagster']}/assets/results_report", wait_until="load")
    page.get_by_text("data_sets_side_by_side", exact=True).first.wait_for(timeout=UI_DEADLINE_MS)
    table = page.locator("table", has_text="best baseline at K").last
    assert "blocks" in table.inner_text() and "hmm" in table.inner_text()
    page.screenshot(path=str(ARTIFACTS / "dagster-results-report.png"), full_page=True)


def test_mlflow_opens_the_experiment_on_its_runs(stack, launched_run, browser):
    """The experiment is a model-training one, and the address make run prints opens it on
    its runs, not on MLflow 3's GenAI start page ("Send your first trace"), where MLflow's UI
    opens any experiment by default."""
    client = MlflowClient(tracking_uri=stack["mlflow"])
    experiment = client.get_experiment_by_name("motion-prototypes")
    assert experiment.tags.get("mlflow.experimentKind") == "custom_model_development"
    parents = client.search_runs(
        [experiment.experiment_id], "tags.`motion.run_level` = 'parent'", max_results=10
    )
    assert parents
    page = browser.new_page(viewport={"width": 1600, "height": 1000})
    page.goto(runs_page(stack["mlflow"], experiment.experiment_id), wait_until="load")
    page.get_by_text(parents[0].info.run_name, exact=False).first.wait_for(timeout=UI_DEADLINE_MS)
    page.screenshot(path=str(ARTIFACTS / "mlflow-experiment.png"))
    assert "Send your first trace" not in page.inner_text("body")

"""The code location loads, names its assets as the design contract says (the asset names
listed in the README), and finds data sets."""

import os
import subprocess
import sys
import textwrap

import dagster as dg

from motion.baselines.registry import baselines_for
from motion.models import MODEL_BY_ID, MOTION_MODELS
from pipelines.definitions import defs
from tests.conftest import PROJECT_DIR, SHARED_ASSETS

DMP_ASSETS = {
    "dmp_models",
    "dmp_similarity",
    "ap_dmp",
    "hac_single_dmp",
    "hac_complete_dmp",
    "hac_average_dmp",
    "hac_ward_dmp",
    "kmeans_dmp",
    "kmedoids_dmp",
    "spectral_dmp",
    "preference_sweep_dmp",
    "subset_then_full_dmp",
    "evaluation_dmp",
    "generated_dmp",
    "motion_library_dmp",
}
HMM_ASSETS = {  # no Ward, no K-means: they need Euclidean vectors, not a distance matrix
    "hmm_models",
    "hmm_similarity",
    "ap_hmm",
    "hac_single_hmm",
    "hac_complete_hmm",
    "hac_average_hmm",
    "kmedoids_hmm",
    "spectral_hmm",
    "preference_sweep_hmm",
    "subset_then_full_hmm",
    "evaluation_hmm",
    "generated_hmm",
    "motion_library_hmm",
}
REPORT_ASSETS = {"experiments_dmp", "experiments_hmm", "results", "results_report"}


def branch(model) -> set[str]:
    """The asset names a registered motion model's branch must have."""
    per_model = [
        "models",
        "similarity",
        "preference_sweep",
        "subset_then_full",
        "evaluation",
        "experiments",
        "generated",
        "motion_library",
    ]
    names = {f"{model.id}_{n}" if n in ("models", "similarity") else f"{n}_{model.id}"
             for n in per_model}  # fmt: skip
    clusterings = ["ap", *(b.stem for b in baselines_for(model.has_features))]
    return names | {f"{name}_{model.id}" for name in clusterings}


def test_definitions_load_with_the_contract_asset_names():
    keys = {key.to_user_string() for key in defs.resolve_asset_graph().get_all_asset_keys()}
    # the design's contract names of the paper's two models, and every model's whole branch
    assert DMP_ASSETS | HMM_ASSETS | REPORT_ASSETS <= keys
    expected = SHARED_ASSETS | {name for model in MOTION_MODELS for name in branch(model)}
    assert keys == expected
    assert DMP_ASSETS | {"experiments_dmp"} == branch(MODEL_BY_ID["dmp"])
    assert HMM_ASSETS | {"experiments_hmm"} == branch(MODEL_BY_ID["hmm"])
    job = defs.resolve_job_def("everything")
    assert isinstance(job.partitions_def, dg.DynamicPartitionsDefinition)
    assert job.partitions_def.name == "datasets"
    assert defs.resolve_sensor_def("dataset_sensor") is not None
    assert defs.resolve_schedule_def("nightly_reprocessing").cron_schedule == "0 2 * * *"
    checks = {key.name for key in defs.resolve_asset_graph().asset_check_keys}
    assert {"recordings_are_distinct", "dmp_similarity_is_symmetric_and_finite"} <= checks


def test_clusterings_read_the_similarity_and_baselines_run_beside_each_other():
    """The lineage reads like the data flow: AP depends on its model's similarity (which
    carries segments, features and settings) and on its sweep (read when stored, for the levels
    it shows), each baseline on the similarity and on AP (for K), never on another baseline."""
    graph = defs.resolve_asset_graph()

    def parents(name):
        return {p.to_user_string() for p in graph.get(dg.AssetKey(name)).parent_keys}

    for model in ("dmp", "hmm"):
        assert parents(f"ap_{model}") == {f"{model}_similarity", f"preference_sweep_{model}"}
        for baseline in baselines_for(has_features=model == "dmp"):
            assert parents(f"{baseline.stem}_{model}") == {f"{model}_similarity", f"ap_{model}"}
        assert parents(f"preference_sweep_{model}") == {f"{model}_similarity"}


def test_loading_the_code_location_registers_the_data_set_folders(tmp_path):
    """With a persistent instance ($DAGSTER_HOME), the folders under the data root are
    partitions as soon as the code location loads (CLI, UI, daemon)."""
    (tmp_path / "data" / "mine" / "recordings").mkdir(parents=True)
    (tmp_path / "data" / "mine" / "recordings" / "r1.csv").write_text("t,x\n0,0\n0.1,1\n0.2,2\n")
    (tmp_path / "data" / "empty_folder").mkdir()
    (tmp_path / "home").mkdir()
    code = textwrap.dedent(
        """
        import dagster as dg
        import pipelines.definitions
        with dg.DagsterInstance.get() as instance:
            print(",".join(instance.get_dynamic_partitions("datasets")))
        """
    )
    env = {
        **os.environ,
        "MOTION_DATA_DIR": str(tmp_path / "data"),
        "DAGSTER_HOME": str(tmp_path / "home"),
    }
    out = subprocess.run(
        [sys.executable, "-c", code],
        env=env,
        cwd=PROJECT_DIR,
        capture_output=True,
        text=True,
        check=True,
    )
    assert out.stdout.strip().splitlines()[-1] == "mine"


def test_the_dmp_branch_never_waits_on_the_hmm_one():
    """A failing HMM step skips only what is downstream of it: nothing of the DMP branch."""
    graph = defs.resolve_asset_graph()

    def ancestors(name: str) -> set[str]:
        seen, todo = set(), [dg.AssetKey(name)]
        while todo:
            for parent in graph.get(todo.pop()).parent_keys:
                if parent.to_user_string() not in seen:
                    seen.add(parent.to_user_string())
                    todo.append(parent)
        return seen

    for name in [*DMP_ASSETS, "experiments_dmp"]:
        assert not ancestors(name) & HMM_ASSETS, name
    assert "hmm_models" in ancestors("experiments_hmm")
    for model in MOTION_MODELS:  # a model's branch reads only the models it uses
        others = {
            name
            for other in MOTION_MODELS
            if other.id != model.id and other.id not in model.uses
            for name in branch(other)
        }
        for name in branch(model):
            assert not ancestors(name) & others, name


def test_concurrent_steps_share_the_cores(monkeypatch):
    from pipelines.executors import executor_from_environment, step_threads

    assert step_threads(2, cores=2) == 1
    assert step_threads(1, cores=2) == 2
    assert step_threads(3, cores=8) == 2
    assert step_threads(4, cores=2) == 1  # never zero
    monkeypatch.delenv("NUMBA_NUM_THREADS", raising=False)
    monkeypatch.setenv("MOTION_EXECUTOR", "multiprocess")
    monkeypatch.setenv("MOTION_MAX_CONCURRENT", "2")
    executor_from_environment()
    assert os.environ["NUMBA_NUM_THREADS"] == str(step_threads(2))  # for the step processes
    monkeypatch.setenv("NUMBA_NUM_THREADS", "7")  # a user's own setting wins
    executor_from_environment()
    assert os.environ["NUMBA_NUM_THREADS"] == "7"

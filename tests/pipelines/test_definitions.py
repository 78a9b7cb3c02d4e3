"""The code location loads, names its assets as DESIGN.md's contract says, and finds data sets."""

import os
import subprocess
import sys
import textwrap

import dagster as dg

from pipelines.definitions import defs
from tests.conftest import PROJECT_DIR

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
    "preference_sweep_dmp",
    "subset_then_full_dmp",
    "evaluation_dmp",
}
HMM_ASSETS = {  # no Ward, no K-means: they need Euclidean vectors, not a distance matrix
    "hmm_models",
    "hmm_similarity",
    "ap_hmm",
    "hac_single_hmm",
    "hac_complete_hmm",
    "hac_average_hmm",
    "kmedoids_hmm",
    "preference_sweep_hmm",
    "subset_then_full_hmm",
    "evaluation_hmm",
}
CONTRACT_ASSETS = {"capture", "segments", "dmp_vs_hmm"} | DMP_ASSETS | HMM_ASSETS


def test_definitions_load_with_the_contract_asset_names():
    keys = {key.to_user_string() for key in defs.resolve_asset_graph().get_all_asset_keys()}
    assert keys == CONTRACT_ASSETS
    job = defs.resolve_job_def("everything")
    assert job.partitions_def is not None
    assert "blocks" in job.partitions_def.get_partition_keys()


def test_baselines_run_beside_each_other_not_after_one_another():
    graph = defs.resolve_asset_graph()
    for model in ("dmp", "hmm"):
        for name in ("hac_single", "hac_average", "kmedoids"):
            key = dg.AssetKey(f"{name}_{model}")
            parents = {p.to_user_string() for p in graph.get(key).parent_keys}
            assert parents == {
                "capture",
                "segments",
                f"{model}_models",
                f"{model}_similarity",
                f"ap_{model}",
            }


def test_a_new_folder_under_the_data_root_is_a_new_partition(tmp_path):
    (tmp_path / "mine" / "recordings").mkdir(parents=True)
    (tmp_path / "mine" / "recordings" / "r1.csv").write_text("t,x\n0,0\n0.1,1\n0.2,2\n")
    (tmp_path / "empty_folder").mkdir()
    code = textwrap.dedent(
        """
        from pipelines.partitions import datasets
        print(",".join(datasets.get_partition_keys()))
        """
    )
    env = {**os.environ, "MOTION_DATA_DIR": str(tmp_path)}
    out = subprocess.run(
        [sys.executable, "-c", code],
        env=env,
        cwd=PROJECT_DIR,
        capture_output=True,
        text=True,
        check=True,
    )
    assert out.stdout.strip() == "mine"

"""A similarity of candidate pairs through the whole branch of a model: AP runs leveraged on
the columns it asks for, the baselines that need every pair are skipped with their reason, the
research assets and the checks run on a dense sample, the library builds; ``pairs`` 'auto'
takes candidate pairs when the dense similarity does not fit the memory budget. On blocks (24
segments) with every candidate, the AP answer is the dense run's."""

from dataclasses import replace

import dagster as dg
import numpy as np
import pytest
from sklearn.metrics import adjusted_rand_score

from assets_defs.capture import capture
from assets_defs.checks import CHECKS
from assets_defs.segments import segments
from motion.baselines.registry import BY_ID, Inputs
from motion.models import MODEL_BY_ID
from pipelines.definitions import model_assets
from tests.conftest import nested_runs, throwaway_resources


def run_branch(tmp_path, model: str, pairs: str | None, selection=None):
    instance = dg.DagsterInstance.ephemeral()
    instance.add_dynamic_partitions("datasets", ["blocks"])
    config = {} if pairs is None else {f"{model}_similarity": {"config": {"pairs": pairs}}}
    result = dg.materialize(
        [
            capture,
            segments,
            *model_assets(MODEL_BY_ID[model]),
            # the similarity's checks (built once, at import, where their warning is filtered)
            *(
                c
                for c in CHECKS
                if {k.asset_key.path[0] for k in c.check_keys} == {f"{model}_similarity"}
            ),
        ],
        selection=selection,
        partition_key="blocks",
        resources=throwaway_resources(tmp_path),
        instance=instance,
        run_config={"ops": config},
        raise_on_error=False,
    )
    return result, instance


def test_the_hmm_branch_on_candidate_pairs(tmp_path):
    dense, _ = run_branch(tmp_path / "dense", "hmm", None, "*ap_hmm")
    result, instance = run_branch(tmp_path / "pairs", "hmm", "candidates")
    assert result.success
    similarity = result.output_for_node("hmm_similarity")
    assert not similarity.dense
    ap = result.output_for_node("ap_hmm")
    assert ap.params["ap_engine"] == "leveraged"
    assert ap.details["note"].endswith("on candidate pairs")
    reference = dense.output_for_node("ap_hmm")
    # every segment a candidate (24 < 1,000): the dense answer, up to the local scales (taken
    # among each segment's 30 proxy neighbours: all 23 others here, so the same)
    assert adjusted_rand_score(reference.labels, ap.labels) == 1.0
    assert ap.params["preference_value"] != reference.params["preference_value"]  # sampled
    for baseline in ("hac_single", "hac_average"):
        run = result.output_for_node(f"{baseline}_hmm")
        assert run.n_clusters == 0
        assert "hmm_similarity at n = 24 holds candidate pairs" in run.details["note"]
    # K-medoids and spectral clustering take the research sample (here: all 24, every pair
    # computed): the baseline on the 24 x 24 similarity
    every_pair = Inputs.from_similarity(similarity.subset(np.arange(24)).matrix)
    for baseline in ("kmedoids", "spectral"):
        run = result.output_for_node(f"{baseline}_hmm")
        assert run.n_clusters == ap.n_clusters
        assert run.params["baseline_sample"] == 24
        assert run.details["note"].startswith("every pair of the 24 segments computed here")
        record = BY_ID[baseline]
        direct = record.cluster(every_pair, ap.n_clusters, record.settings())
        assert adjusted_rand_score(direct.labels, run.labels) == 1.0
    table = result.output_for_node("evaluation_hmm").set_index("algorithm")
    assert table.loc["ap", "note"].startswith("leveraged AP")
    assert table.loc["hac-average", "note"].startswith("skipped: hac_average_hmm needs every")
    assert table.loc["kmedoids", "note"].startswith("every pair of the 24 segments")
    experiments = result.output_for_node("experiments_hmm")
    assert set(experiments.rows["features"]) == {"hmm, self-tuning", "hmm, none"}
    assert len(result.output_for_node("motion_library_hmm").entries) == ap.n_clusters
    checks = {e.check_name: e for e in result.get_asset_check_evaluations()}
    symmetric = checks["hmm_similarity_is_symmetric_and_finite"]
    assert symmetric.passed
    assert symmetric.metadata["checked_on"].value.startswith("candidate pairs: checked on 24")
    logged = nested_runs(f"sqlite:///{tmp_path / 'pairs' / 'mlflow.db'}")
    row = logged[logged["tags.algorithm"] == "ap"].iloc[0]
    assert row["params.ap_engine"] == "leveraged"
    messages = [record.message for record in instance.all_logs(result.run_id)]
    assert any("hmm_similarity: candidate pairs (pairs 'candidates')" in m for m in messages)


def test_pairs_auto_takes_candidate_pairs_over_the_budget(tmp_path, monkeypatch):
    """8 kB: the dense DTW similarity (9 kB) does not fit, so 'auto' computes candidate pairs;
    leveraged AP takes 16 candidate columns (8,000 // (20 x 24)), the budget's cap."""
    monkeypatch.setenv("MOTION_MEMORY_BUDGET_GB", str(8_000 / 2**30))
    result, instance = run_branch(tmp_path, "dtw", None, "*ap_dtw")
    assert result.success
    assert not result.output_for_node("dtw_similarity").dense
    ap = result.output_for_node("ap_dtw")
    assert ap.params["leveraged_candidates"] == 16
    messages = [record.message for record in instance.all_logs(result.run_id)]
    assert any(
        "dtw_similarity at n = 24 segments needs about 9.0 kB" in m
        and "candidate pairs instead" in m
        for m in messages
    )
    # and 'all' keeps the dense similarity, which then stops in one line
    stopped, _ = run_branch(tmp_path / "all", "dtw", "all", "*dtw_similarity")
    assert not stopped.success
    [failure] = stopped.get_step_failure_events()
    assert "needs about 9.0 kB" in str(failure.step_failure_data.error)


def test_the_fused_branch_follows_its_components_onto_candidate_pairs(tmp_path):
    """The HMM similarity as candidate pairs, the other components dense: fused_similarity's
    'auto' takes candidate pairs too (it could not have every pair of the HMM), AP runs
    leveraged on the fused columns and finds the dense fusion's answer (24 segments: every
    one a candidate), the research assets run on all pairs of the 24, the library builds."""
    from motion.ap.policy import cluster
    from motion.models.fused import fit_fusion, fused_similarity
    from motion.settings import APSettings, FusedSettings, NoSettings

    fused = MODEL_BY_ID["fused"]
    assets = [capture, segments, *model_assets(fused)]
    for component in fused.uses:
        assets += model_assets(MODEL_BY_ID[component])
    wanted = ["ap_fused", "experiments_fused", "kmedoids_fused", "hac_single_fused"]
    wanted.append("motion_library_fused")
    instance = dg.DagsterInstance.ephemeral()
    instance.add_dynamic_partitions("datasets", ["blocks"])
    result = dg.materialize(
        assets,
        selection=dg.AssetSelection.assets(*wanted).upstream(),
        partition_key="blocks",
        resources=throwaway_resources(tmp_path),
        instance=instance,
        run_config={"ops": {"hmm_similarity": {"config": {"pairs": "candidates"}}}},
    )
    assert result.success
    similarity = result.output_for_node("fused_similarity")
    assert not similarity.dense
    messages = [record.message for record in instance.all_logs(result.run_id)]
    assert any(
        "fused_similarity: candidate pairs, as its components' (hmm_similarity) hold" in m
        for m in messages
    )
    ap = result.output_for_node("ap_fused")
    assert ap.params["ap_engine"] == "leveraged"
    # the reference: the dense fusion of the same components (the HMM's 24 x 24 computed
    # here), clustered by the same policy
    upstream = {c: result.output_for_node(f"{c}_similarity") for c in fused.uses}
    upstream["hmm"] = upstream["hmm"].subset(np.arange(24))
    found = similarity.segments
    dense = fused_similarity(fit_fusion(found, FusedSettings(), upstream=upstream), found, None)
    reference = cluster(
        replace(similarity, matrix=dense.matrix), APSettings(), step="ap_fused"
    ).result
    assert adjusted_rand_score(reference.labels, ap.labels) == 1.0
    run = result.output_for_node("hac_single_fused")
    assert run.n_clusters == 0
    assert "fused_similarity at n = 24 holds candidate pairs" in run.details["note"]
    assert result.output_for_node("kmedoids_fused").n_clusters == ap.n_clusters
    experiments = result.output_for_node("experiments_fused")
    # the configured fusion on the 24's pairs, and its variants (on all pairs of the 24)
    assert set(experiments.rows["features"]) == {
        "fused, median, with rocket",
        "fused, rank, with rocket",
        "fused, median",
    }
    assert len(result.output_for_node("motion_library_fused").entries) == ap.n_clusters
    with pytest.raises(ValueError, match=r"hmm_similarity hold\(s\) candidate pairs \(n = 24\)"):
        fused_similarity(result.output_for_node("fused_models"), found, NoSettings())


def test_a_feature_model_on_candidate_pairs_keeps_k_means_and_its_library(tmp_path):
    """The DMP similarity as candidate pairs: K-means runs on the weight vectors (no dense
    matrix needed), Ward and the rest are skipped, the library stores the vectors."""
    dense, _ = run_branch(tmp_path / "dense", "dmp", None, "*ap_dmp")
    result, _ = run_branch(tmp_path / "pairs", "dmp", "candidates")
    assert result.success
    similarity = result.output_for_node("dmp_similarity")
    assert not similarity.dense and similarity.features.shape[0] == 24
    ap = result.output_for_node("ap_dmp")
    assert adjusted_rand_score(dense.output_for_node("ap_dmp").labels, ap.labels) == 1.0
    assert result.output_for_node("kmeans_dmp").n_clusters == ap.n_clusters
    assert result.output_for_node("hac_ward_dmp").n_clusters == 0
    library = result.output_for_node("motion_library_dmp")
    assert len(library.entries) == ap.n_clusters
    assert all(e.representations["dmp"] is not None for e in library.entries)


def test_k_medoids_and_spectral_above_the_size_rule_run_on_the_research_sample(
    tmp_path, monkeypatch
):
    """BASELINE_SAMPLE_ABOVE 10 and a research sample of 12 make blocks' 24 segments a big data
    set: K-medoids and spectral clustering run on the 12, every other segment joins its
    nearest sample medoid (checked on the similarity), and they say so; HAC runs on every
    pair as before."""
    from motion.baselines import registry
    from motion.settings import RESEARCH_SEED
    from motion.similarity.matrices import research_sample

    monkeypatch.setattr(registry, "BASELINE_SAMPLE_ABOVE", 10)
    monkeypatch.setattr(registry, "RESEARCH_SAMPLE", 12)
    wanted = ["kmedoids_dmp", "spectral_dmp", "hac_average_dmp"]
    result, _ = run_branch(tmp_path, "dmp", None, dg.AssetSelection.assets(*wanted).upstream())
    assert result.success
    S = result.output_for_node("dmp_similarity").matrix
    sample = research_sample(24, 12, RESEARCH_SEED)
    rest = np.setdiff1d(np.arange(24), sample)
    for baseline in ("kmedoids", "spectral"):
        run = result.output_for_node(f"{baseline}_dmp")
        assert run.params["baseline_sample"] == 12
        assert run.details["note"].startswith(
            "on a seeded sample of 12 of 24 segments (seed 0), every other segment given the "
            "cluster of its nearest sample medoid: above 10 segments"
        )
        medoids = run.exemplars
        assert set(medoids) <= set(sample)
        assert np.array_equal(run.labels[medoids], np.arange(len(medoids)))
        assert np.array_equal(run.labels[rest], np.argmax(S[np.ix_(rest, medoids)], axis=1))
    hac = result.output_for_node("hac_average_dmp")
    assert "baseline_sample" not in hac.params and hac.n_clusters == 4


def test_pairs_auto_takes_candidate_pairs_above_the_models_size_rule(tmp_path):
    """A model's candidate_pairs_above (the HMM's 7,500) at 10: 'auto' on blocks' 24 segments
    computes candidate pairs though the dense similarity fits, and says why."""
    hmm = replace(MODEL_BY_ID["hmm"], candidate_pairs_above=10)
    instance = dg.DagsterInstance.ephemeral()
    instance.add_dynamic_partitions("datasets", ["blocks"])
    result = dg.materialize(
        [capture, segments, *model_assets(hmm)],
        selection=dg.AssetSelection.assets("hmm_similarity").upstream(),
        partition_key="blocks",
        resources=throwaway_resources(tmp_path),
        instance=instance,
    )
    assert result.success
    assert not result.output_for_node("hmm_similarity").dense
    messages = [record.message for record in instance.all_logs(result.run_id)]
    assert any(
        "hmm_similarity at n = 24 segments: candidate pairs (pairs 'auto' above 10 segments" in m
        for m in messages
    )

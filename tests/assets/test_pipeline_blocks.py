"""The whole asset graph materialized in pytest on the blocks data set, with a throw-away IO
store and MLflow SQLite store; the results are read back from Dagster and from MLflow."""

import itertools
from dataclasses import replace

import dagster as dg
import mlflow
import numpy as np
import pandas as pd
import pytest
from sklearn.metrics import adjusted_rand_score

from motion.ap.engine import affinity_propagation
from motion.ap.label_free import levels, model_consensus
from motion.baselines.registry import baselines_for
from motion.data.metrics import scores
from motion.data.segmentation import true_labels
from motion.models import MODEL_IDS, MOTION_MODELS
from motion.models.dmp.features import FEATURE_VARIANTS
from motion.models.fused import variant_name
from motion.settings import FUSED_NORMALISATIONS, HMM_SCALINGS, FusedSettings
from pipelines.definitions import ASSETS, CHECKS
from resources.ap_messages import APMessageStore
from resources.mlflow_tracking import MLflowTracking
from resources.stored_values import StoredValues
from tests.conftest import CLUSTERING_ALGORITHMS, expected_mlflow_runs, mlflow_store


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    folder = tmp_path_factory.mktemp("pipeline")
    return {
        "uri": mlflow_store(folder),
        "resources": {
            "mlflow": MLflowTracking(tracking_uri=f"sqlite:///{folder / 'mlflow.db'}"),
            "ap_messages": APMessageStore(base_dir=str(folder / "messages")),
            "io_manager": StoredValues(base_dir=str(folder / "storage")),
        },
        # a second data set registered: the run must still touch only the blocks partition
        "instance": _instance_with("blocks", "lasa"),
    }


def _instance_with(*datasets):
    instance = dg.DagsterInstance.ephemeral()
    instance.add_dynamic_partitions("datasets", list(datasets))
    return instance


@pytest.fixture(scope="module")
def full_run(store):
    result = dg.materialize(
        [*ASSETS, *CHECKS],
        partition_key="blocks",
        resources=store["resources"],
        instance=store["instance"],
    )
    assert result.success
    return result


def test_default_preference_gives_the_four_motion_types(full_run):
    ap = full_run.output_for_node("ap_dmp")
    segments = full_run.output_for_node("segments")
    assert ap.n_clusters == 4
    assert ap.converged
    assert ap.scores["ari"] == 1.0
    truth = true_labels(segments)
    # each exemplar is a recording of its own cluster's motion type
    assert sorted(truth[ap.exemplars].tolist()) == ["LR", "LRt", "RL", "RLt"]


def test_default_preference_lies_in_the_stable_four_cluster_range(full_run):
    sweep = full_run.output_for_node("preference_sweep_dmp")
    dataset = full_run.output_for_node("capture")
    default = float(dataset.defaults["dmp"]["preference"])
    ranges = sweep.ranges
    four = ranges[ranges["n_clusters"] == 4]
    assert len(four) == 1, ranges
    assert four["preference_low"].iloc[0] <= default <= four["preference_high"].iloc[0]
    assert four["n_points"].iloc[0] >= 5  # a range, not a lucky grid point
    assert sweep.median.n_clusters == 2


def test_median_preference_splits_left_to_right_from_right_to_left(full_run, store):
    result = dg.materialize(
        ASSETS,
        partition_key="blocks",
        resources=store["resources"],
        instance=store["instance"],
        selection=["ap_dmp"],
        run_config={"ops": {"ap_dmp": {"config": {"preference": "median"}}}},
    )
    ap = result.output_for_node("ap_dmp")
    truth = true_labels(full_run.output_for_node("segments"))
    direction = np.array([label.startswith("LR") for label in truth])
    assert ap.n_clusters == 2
    assert scores(ap.labels, direction)["ari"] == 1.0


def test_evaluation_table_has_every_algorithm(full_run):
    table = full_run.output_for_node("evaluation_dmp")
    assert set(table["algorithm"]) == CLUSTERING_ALGORITHMS
    assert (table["n_clusters"] == 4).all()  # baselines are cut at AP's number of clusters
    assert table.loc[table["algorithm"] == "kmedoids", "ari"].iloc[0] == 1.0
    ward = table.loc[table["algorithm"] == "hac-ward", "exact_levels"].iloc[0]
    assert "4" in ward.split(",")


def test_subset_then_full(full_run):
    trials = full_run.output_for_node("subset_then_full_dmp")
    assert len(trials) == 10
    assert (trials["subset_size"] == round(0.7 * 24)).all()
    # Subsets with fewer members per type sometimes merge two types at the same preference
    # (measured: 6 of 10 trials keep all four clusters), but never cut a cluster across.
    assert trials["survived"].mean() >= 0.5
    assert trials["nested"].all()
    assert (trials.loc[trials["survived"], "ari_with_full"] == 1.0).all()


def test_mlflow_holds_one_nested_run_per_clustering(full_run, store):
    mlflow.set_tracking_uri(store["uri"])
    runs = mlflow.search_runs(
        experiment_names=["motion-prototypes"],
        filter_string=f"tags.dagster_run_id = '{full_run.run_id}'",
    )
    parents = runs[runs["tags.motion.run_level"] == "parent"]
    assert len(parents) == 1
    parent_id = parents["run_id"].iloc[0]
    children = runs[(runs["tags.mlflow.parentRunId"] == parent_id) & (runs["tags.model"] == "dmp")]
    children = children[children["tags.experiment"] != "results"]  # the experiments asset's
    assert set(children["tags.algorithm"]) == CLUSTERING_ALGORITHMS | {
        "ap-sweep",
        "ap-subset",
        "generation",
        "library",
    }
    clusterings = children[children["tags.algorithm"].isin(CLUSTERING_ALGORITHMS)]
    assert len(clusterings) == len(CLUSTERING_ALGORITHMS)
    # the README's search for "the clusterings of one run": exactly those, both models
    documented = mlflow.search_runs(
        experiment_names=["motion-prototypes"],
        filter_string=f"tags.dataset = 'blocks' and tags.dagster_run_id = '{full_run.run_id}' "
        "and tags.`motion.run_level` = 'clustering'",
    )
    every_clustering = runs[
        runs["tags.algorithm"].isin(CLUSTERING_ALGORITHMS) & (runs["tags.experiment"] != "results")
    ]
    assert set(documented["run_id"]) == set(every_clustering["run_id"])
    assert set(documented["tags.model"]) == set(MODEL_IDS)
    assert (clusterings["tags.dataset"] == "blocks").all()
    assert (clusterings["tags.model"] == "dmp").all()
    assert (clusterings["tags.features"] == "paper").all()
    # every model's runs, counted: its assets' and its experiment rows (tests/conftest.py)
    nested = runs[runs["tags.mlflow.parentRunId"] == parent_id]
    for model in MOTION_MODELS:
        asset_runs, experiment_rows = expected_mlflow_runs(model)
        mine = nested[nested["tags.model"] == model.id]
        assert (mine["tags.experiment"] == "results").sum() == experiment_rows, model.id
        assert (mine["tags.experiment"] != "results").sum() == asset_runs, model.id
    hmm = runs[(runs["tags.model"] == "hmm") & (runs["tags.experiment"] != "results")]
    assert len(hmm) and (hmm["tags.features"] == "hmm").all()  # not the DMP's "paper"
    assert (runs["status"] == "FINISHED").all()  # every run opened by a step was closed
    for metric in ("n_clusters", "ari", "nmi", "purity", "seconds"):
        assert clusterings[f"metrics.{metric}"].notna().all(), metric
    ap = clusterings[clusterings["tags.algorithm"] == "ap"].iloc[0]
    assert ap["metrics.n_clusters"] == 4 and ap["metrics.ari"] == 1.0
    assert ap["metrics.converged"] == 1.0 and ap["metrics.iterations"] > 0
    assert ap["params.preference"] == "-0.73" and ap["params.damping"] == "0.9"
    assert ap["params.n_basis"] == "10"
    assert ap["params.threshold"] == "0.01" and ap["params.n_segments"] == "24"
    kmeans = clusterings[clusterings["tags.algorithm"] == "kmeans"].iloc[0]
    assert kmeans["params.init"] == "k-means++"
    assert kmeans["metrics.ari_kmeanspp"] == 1.0 and kmeans["metrics.ari_random"] >= 0

    client = mlflow.MlflowClient(tracking_uri=store["uri"])
    artifacts = {a.path for a in client.list_artifacts(ap["run_id"])}
    assert {
        "labels.csv",
        "exemplars.csv",
        "confusion.csv",
        "confusion.png",
        "similarity_by_cluster.png",
        "clusters.png",
        "segment_map.png",
        "segment_map.csv",
    } <= artifacts
    kmeans_artifacts = {a.path for a in client.list_artifacts(kmeans["run_id"])}
    assert "confusion.png" in kmeans_artifacts  # a baseline's one plot, with labels
    assert not {"clusters.png", "similarity_by_cluster.png", "segment_map.png"} & kmeans_artifacts
    assert {a.path for a in client.list_artifacts(parent_id)} >= {
        "evaluation_dmp.csv",
        "evaluation_dmp.md",
    }


def test_asset_metadata_is_attached(full_run):
    materializations = {
        m.asset_key.to_user_string(): m for m in full_run.asset_materializations_for_node("ap_dmp")
    }
    metadata = materializations["ap_dmp"].metadata
    assert metadata["n_clusters"].value == 4
    assert metadata["ari"].value == 1.0
    assert "LRt" in metadata["confusion"].value
    # the plot on the asset page: a short link to the MLflow artifact, which Dagster renders
    # inline (1000 characters or more hide behind "[Show Markdown]"), and the embedded copy
    run_id = metadata["mlflow_run_id"].value
    plot = metadata["clusters_plot"].value
    assert len(plot) < 1000 and f"path=clusters.png&run_uuid={run_id}" in plot
    assert metadata["clusters_plot_embedded"].value.startswith(
        "![segments per cluster](data:image/png"
    )
    assert f"path=segment_map.png&run_uuid={run_id}" in metadata["segment_map"].value
    assert metadata["segment_map_embedded"].value.startswith(
        "![map of the segments](data:image/png"
    )
    assert metadata["mlflow_run"].value.endswith(f"/#/runs/{run_id}")
    evaluation = next(iter(full_run.asset_materializations_for_node("evaluation_dmp"))).metadata
    table = evaluation["table"].value  # a Dagster table: shown inline, whatever its size
    assert {r.data["algorithm"] for r in table.records} == CLUSTERING_ALGORITHMS
    assert [c.name for c in table.schema.columns][:4] == ["algorithm", "asset", "n_clusters", "ari"]


def test_the_parent_run_holds_the_evaluation_as_an_mlflow_table(full_run, store):
    client = mlflow.tracking.MlflowClient(tracking_uri=store["uri"])
    experiment = client.get_experiment_by_name("motion-prototypes")
    parent = client.search_runs(
        [experiment.experiment_id],
        f"tags.`motion.run_level` = 'parent' and tags.dagster_run_id = '{full_run.run_id}'",
    )[0]
    logged = client.load_table(
        experiment.experiment_id, "evaluation_dmp.json", run_ids=[parent.info.run_id]
    )
    expected = full_run.output_for_node("evaluation_dmp")
    assert list(logged["algorithm"]) == list(expected["algorithm"])
    assert np.allclose(logged["ari"].astype(float), expected["ari"], equal_nan=True)
    # a clustering's first metric is its ARI: what MLflow's compare view plots first
    ap = client.search_runs(
        [experiment.experiment_id],
        f"tags.dagster_run_id = '{full_run.run_id}' and tags.algorithm = 'ap' "
        "and tags.model = 'dmp' and tags.`motion.run_level` = 'clustering'",
    )[0]
    assert next(iter(client.get_run(ap.info.run_id).data.metrics)) == "ari"


def test_hmm_branch_on_blocks(full_run):
    ap = full_run.output_for_node("ap_hmm")
    sweep = full_run.output_for_node("preference_sweep_hmm")
    # ap_hmm runs at the median preference (blocks sets no HMM preference)
    assert ap.params["preference"] == "median"
    assert sweep.median.n_clusters == ap.n_clusters
    # a clean split: no cluster mixes left-to-right with right-to-left motions
    truth = true_labels(full_run.output_for_node("segments"))
    direction = np.array([label.startswith("LR") for label in truth])
    for k in range(ap.n_clusters):
        assert len(set(direction[ap.labels == k])) == 1
    assert ap.scores["ari"] > 0.6
    table = full_run.output_for_node("evaluation_hmm")
    applicable = table[table["asset"].str.endswith("_hmm")]
    assert set(applicable["algorithm"]) == {"ap", *(b.id for b in baselines_for(False))}
    assert "spectral" in set(applicable["algorithm"])  # a baseline added through the registry
    not_applicable = table[~table["asset"].str.endswith("_hmm")]
    assert set(not_applicable["algorithm"]) == {"hac-ward", "kmeans"}
    assert (not_applicable["asset"].str.contains("not applicable")).all()


def test_the_sweep_shows_its_stable_levels_with_a_map_each(full_run, store):
    """Issue 48: the levels the sweep finds stable (K, preference range, width, silhouette, ARI)
    in the sweep asset's metadata and MLflow run, with a map of the segments per widest level."""
    sweep = full_run.output_for_node("preference_sweep_rocket")
    metadata = next(iter(full_run.asset_materializations_for_node("preference_sweep_rocket")))
    table = metadata.metadata["levels"].value
    assert "n_clusters" in table and "grid_points" in table and "silhouette" in table
    widest = levels(sweep)
    assert widest["grid_points"].is_monotonic_decreasing
    assert widest["n_clusters"].iloc[0] == 4  # blocks' four motion types are the widest level
    assert f"level_{widest['n_clusters'].iloc[0]}_map" in metadata.metadata
    mlflow.set_tracking_uri(store["uri"])
    run_id = metadata.metadata["mlflow_run_id"].value
    files = {f.path for f in mlflow.MlflowClient().list_artifacts(run_id)}
    assert {"levels.csv", "level_4_map.png", "merging.png"} <= files
    assert "merging" in metadata.metadata  # the dendrogram of the median's exemplars merging
    # the same levels on ap_rocket, its answer marked, in its metadata and MLflow run
    ap = full_run.output_for_node("ap_rocket")
    ap_metadata = next(iter(full_run.asset_materializations_for_node("ap_rocket"))).metadata
    shown = ap_metadata["levels"].value
    assert "this_answer" in shown and "preference_sweep_rocket" in shown
    logged = pd.read_csv(
        mlflow.artifacts.download_artifacts(f"runs:/{ap.mlflow_run_id}/levels.csv")
    )
    assert list(logged["n_clusters"]) == list(widest["n_clusters"])
    assert list(logged.loc[logged["this_answer"], "n_clusters"]) == [ap.n_clusters]


def test_hmm_runs_are_logged_beside_the_dmp_ones(full_run, store):
    mlflow.set_tracking_uri(store["uri"])
    runs = mlflow.search_runs(
        experiment_names=["motion-prototypes"],
        filter_string=f"tags.dagster_run_id = '{full_run.run_id}' and tags.model = 'hmm'",
    )
    runs = runs[runs["tags.experiment"] != "results"]  # the experiments asset's rows
    assert set(runs["tags.algorithm"]) == {
        "ap",
        *(baseline.id for baseline in baselines_for(has_features=False)),
        "ap-sweep",
        "ap-subset",
        "generation",
        "library",
    }
    ap = runs[runs["tags.algorithm"] == "ap"].iloc[0]
    assert ap["params.n_states"] == "5" and ap["metrics.ari"] > 0.6
    parent_id = ap["tags.mlflow.parentRunId"]
    client = mlflow.MlflowClient(tracking_uri=store["uri"])
    names = {a.path for a in client.list_artifacts(parent_id)}
    assert {f"evaluation_{m}.md" for m in MODEL_IDS} <= names
    assert {f"evaluation_{m}.png" for m in MODEL_IDS} <= names  # ARI/NMI per algorithm
    assert {"model_agreement.md", "model_agreement.png", "model_agreement_dmp_vs_hmm.csv"} <= names


def test_model_agreement_compares_every_pair_of_models(full_run):
    table = full_run.output_for_node("model_agreement").set_index("models")
    assert len(table) == len(MODEL_IDS) * (len(MODEL_IDS) - 1) // 2
    runs = {m: full_run.output_for_node(f"ap_{m}") for m in MODEL_IDS}
    for a, b in itertools.combinations(MODEL_IDS, 2):
        row = table.loc[f"{a} vs {b}"]
        assert row["ari"] == pytest.approx(adjusted_rand_score(runs[a].labels, runs[b].labels))
        assert row[f"clusters_{a}"] == runs[a].n_clusters
        common = set(runs[a].exemplars) & set(runs[b].exemplars)
        assert row["exemplars_in_common"] == len(common)


def test_the_models_consensus_combines_every_models_sweep(full_run, store):
    """model_consensus: the consensus of the stored sweeps of every model (recomputed here from
    them), blocks' four types, its MLflow run and its part of the results section."""
    found = full_run.output_for_node("model_consensus")
    sweeps = {m: full_run.output_for_node(f"preference_sweep_{m}") for m in MODEL_IDS}
    again = model_consensus(sweeps)
    np.testing.assert_array_equal(found.labels, again.labels)
    assert found.details["models"] == list(MODEL_IDS)
    assert found.n_clusters == 4 and found.scores["ari"] == 1.0
    segments = full_run.output_for_node("segments").segments
    assert sorted(segments[int(e)].label for e in found.exemplars) == sorted(
        {s.label for s in segments}
    )  # one exemplar of each type
    mlflow.set_tracking_uri(store["uri"])
    run = mlflow.get_run(found.mlflow_run_id)
    assert run.data.tags["algorithm"] == "consensus" and run.data.metrics["n_clusters"] == 4
    files = {f.path for f in mlflow.MlflowClient().list_artifacts(found.mlflow_run_id)}
    assert {"labels.csv", "lifetimes.csv", "map.png"} <= files
    text = full_run.output_for_node("results").text
    assert "### The models' consensus" in text and "blocks_consensus_map.png" in text


def test_rematerializing_ap_warm_starts_from_the_saved_messages(full_run, store):
    cold = full_run.output_for_node("ap_dmp")
    assert not cold.details["warm_start"]
    again = dg.materialize(
        ASSETS,
        partition_key="blocks",
        resources=store["resources"],
        instance=store["instance"],
        selection=["ap_dmp"],
    )
    warm = again.output_for_node("ap_dmp")
    assert warm.details["warm_start"]
    assert np.array_equal(warm.labels, cold.labels)
    assert np.array_equal(warm.exemplars, cold.exemplars)
    # started at the converged messages: only the convergence_iter confirmation iterations
    assert warm.n_iter == 100 < cold.n_iter


def test_experiments_compare_every_algorithm_at_the_true_k(full_run):
    experiments = [full_run.output_for_node(f"experiments_{m}") for m in MODEL_IDS]
    rows = pd.concat([e.rows for e in experiments])
    restarts = pd.concat([e.restarts for e in experiments])
    paper = rows[(rows["model"] == "dmp") & (rows["features"] == "paper")].set_index("algorithm")
    assert (paper.loc[paper.index.str.endswith("true-k"), "n_clusters"] == 4).all()
    assert paper.loc["ap-true-k", "ari"] == 1.0
    # the median preference gives the direction split, as ap-median in the sweep
    sweep = full_run.output_for_node("preference_sweep_dmp")
    assert paper.loc["ap-median", "n_clusters"] == sweep.median.n_clusters == 2
    assert set(rows["features"]) == {
        *(variant.name for variant in FEATURE_VARIANTS),  # the DMP's
        *(f"hmm, {scaling}" for scaling in HMM_SCALINGS),
        # the fusion as configured, with the other normalisation, and with the optional
        # component (rocket) the other way round from its setting
        *(variant_name(replace(FusedSettings(), normalisation=n)) for n in FUSED_NORMALISATIONS),
        variant_name(replace(FusedSettings(), with_rocket=not FusedSettings.with_rocket)),
        *(m.features_tag for m in MOTION_MODELS if m.variants is None),
    }
    # AP at the median merged to the highest silhouette: a label-free row of every model
    assert set(rows[rows["algorithm"] == "ap-merged"]["model"]) == set(MODEL_IDS)
    assert set(rows["model"]) == set(MODEL_IDS)
    assert set(restarts["algorithm"]) == {"kmeans", "kmedoids"}
    assert restarts["p_best"].between(0, 1).all()


def test_results_report_is_written_and_logged(full_run, store):
    import os
    from pathlib import Path

    report = Path(os.environ["MOTION_DOCS_DIR"]) / "results.md"
    text = report.read_text()
    assert "## Summary" in text and "## blocks" in text and "## Experiment variants" in text
    # the library's headline, even in a report of one data set (whose own rows may pick another)
    from motion.settings import HEADLINE_MODEL

    assert f"**Headline model: `{HEADLINE_MODEL}`** (the library's default)" in text
    assert full_run.output_for_node("results_report") == text
    experiment_tags = (
        mlflow.tracking.MlflowClient(tracking_uri=store["uri"])
        .get_experiment_by_name("motion-prototypes")
        .tags
    )
    assert experiment_tags["headline_model"] == HEADLINE_MODEL
    assert (report.parent / "results" / "blocks_sweeps.png").stat().st_size > 1000
    # the map of the headline model's AP clustering, as its asset logged it
    headline_map = report.parent / "results" / "blocks_map.png"
    assert headline_map.read_bytes() == full_run.output_for_node(f"ap_{HEADLINE_MODEL}").map_image
    assert "(results/blocks_map.png)" in text
    section = full_run.output_for_node("results")
    assert section.text and section.text in text
    assert full_run.output_for_node("results_report") == text  # the report is its value
    client = mlflow.tracking.MlflowClient(tracking_uri=store["uri"])
    experiment = client.get_experiment_by_name("motion-prototypes")
    runs = client.search_runs([experiment.experiment_id], "tags.experiment = 'results'")
    rows = [full_run.output_for_node(f"experiments_{m}").rows for m in MODEL_IDS]
    assert len(runs) == sum(len(r) for r in rows)
    ap_k = [
        r
        for r in runs
        if r.data.tags["algorithm"] == "ap-true-k" and r.data.tags["features"] == "paper"
    ]
    assert len(ap_k) == 1 and ap_k[0].data.metrics["n_clusters"] == 4
    parents = client.search_runs(
        [experiment.experiment_id],
        f"tags.`motion.run_level` = 'parent' and tags.dagster_run_id = '{full_run.run_id}'",
    )
    assert len(parents) == 1
    artifacts = {a.path for a in client.list_artifacts(parents[0].info.run_id)}
    assert "results_blocks.md" in artifacts and "results_blocks.csv" in artifacts
    # the label-free preference beside the median, scored from the sweep: the same as AP run
    # directly at the chosen preference
    assert "## Choosing the preference without labels" in text
    for model in MODEL_IDS:
        row = section.rows[
            (section.rows["model"] == model) & (section.rows["algorithm"] == "ap-silhouette")
        ]
        choice = full_run.output_for_node(f"preference_sweep_{model}").silhouette
        S = full_run.output_for_node(f"{model}_similarity").matrix
        direct = affinity_propagation(S, preference=choice.preference)
        segments = full_run.output_for_node("segments")
        assert len(row) == 1 and row["n_clusters"].iloc[0] == direct.n_clusters
        assert row["ari"].iloc[0] == adjusted_rand_score(true_labels(segments), direct.labels)
    # the report asset's page shows every data set's summary side by side, inline
    report_metadata = next(iter(full_run.asset_materializations_for_node("results_report")))
    side_by_side = report_metadata.metadata["data_sets_side_by_side"].value
    assert {(r.data["dataset"], r.data["model"]) for r in side_by_side.records} == {
        ("blocks", model) for model in MODEL_IDS
    }


def test_generated_dmp_measures_the_exemplars_against_their_members(full_run, store):
    generation = full_run.output_for_node("generated_dmp")
    exemplar = generation.table[generation.table["generator"] == "exemplar"]
    assert len(exemplar) == 24  # every segment, regenerated from its cluster's exemplar
    assert generation.summary["exemplar_nrmse_max"] < 0.10
    client = mlflow.MlflowClient(tracking_uri=store["uri"])
    run = client.search_runs(
        [client.get_experiment_by_name("motion-prototypes").experiment_id],
        f"tags.dagster_run_id = '{full_run.run_id}' and tags.algorithm = 'generation' "
        "and tags.model = 'dmp'",
    )[0]
    assert run.data.metrics["exemplar_nrmse_median"] == pytest.approx(
        generation.summary["exemplar_nrmse_median"]
    )
    assert {a.path for a in client.list_artifacts(run.info.run_id)} >= {
        "regeneration.csv",
        "regenerated.png",
    }


def test_the_library_is_registered_and_recognises_new_recordings(full_run, store):
    from motion.data import blocks as blocks_generator
    from motion.library.serving import frame_table

    library = full_run.output_for_node("motion_library_dmp")
    assert len(library.entries) == 4
    client = mlflow.MlflowClient(tracking_uri=store["uri"])
    versions = client.search_model_versions("name = 'motion-blocks-dmp'")
    assert [v.tags["dagster_run_id"] for v in versions] == [full_run.run_id]
    mlflow.set_tracking_uri(store["uri"])
    model = mlflow.pyfunc.load_model("models:/motion-blocks-dmp/latest")
    recordings, labels = blocks_generator.generate(9)
    table = model.predict(frame_table(recordings))
    truth = {label.recording_id: label.label for label in labels}
    assert list(table["label"]) == [truth[r] for r in table["recording_id"]]
    assert not table["novel"].any()
    for model in MODEL_IDS:  # every model's library is registered and recognises the types
        assert client.search_model_versions(f"name = 'motion-blocks-{model}'")
        served = mlflow.pyfunc.load_model(f"models:/motion-blocks-{model}/latest")
        found = served.predict(frame_table(recordings))
        right = (found["label"] == [truth[r] for r in found["recording_id"]]).mean()
        assert right >= 0.75, (model, right)


def test_the_rocket_library_keeps_the_transform_of_rocket_models_equal_to_a_fresh_fit(full_run):
    """motion_library_rocket takes rocket_models' MiniRocket + PCA transform instead of fitting
    it again (it reads rocket_models; library_settings takes a given transform as it is), and
    that transform is what the library's own fit would give, array for array."""
    from motion.library.build import library_settings

    library = full_run.output_for_node("motion_library_rocket")
    features = full_run.output_for_node("rocket_models")
    assert library.settings.transforms["rocket"].to_dict() == features.transform.to_dict()
    capture = full_run.output_for_node("capture")
    segments = full_run.output_for_node("segments")

    def transform(**fitted):
        settings = library_settings(
            "rocket",
            capture.channels,
            segments.settings,
            capture.defaults,
            segments=segments,
            given={"rocket": features.settings},
            **fitted,
        )
        return settings.transforms["rocket"]

    fresh = transform()
    given = transform(fitted_transforms={"rocket": features.transform})
    assert given is features.transform and fresh is not features.transform
    stored, refitted = features.transform.to_dict(), fresh.to_dict()
    assert stored == refitted  # every kernel, scale, mean and component, exactly
    assert len(stored["components"]) > 0


def test_preference_silhouette_runs_ap_at_the_sweeps_label_free_choice(tmp_path, store):
    """`preference: silhouette` in the run config: AP at the preference of the sweep's
    highest-silhouette partition, and its MLflow run says which mode chose it."""
    resources = {
        **store["resources"],
        "io_manager": StoredValues(base_dir=str(tmp_path / "storage")),
        "ap_messages": APMessageStore(base_dir=str(tmp_path / "messages")),
    }
    result = dg.materialize(
        ASSETS,
        partition_key="blocks",
        resources=resources,
        instance=store["instance"],
        selection=["capture", "segments", "dmp_models", "dmp_similarity", "ap_dmp"]
        + ["preference_sweep_dmp", "trajectory_models", "trajectory_similarity", "ap_trajectory"],
        run_config={
            "ops": {
                "ap_dmp": {"config": {"preference": "silhouette"}},
                "ap_trajectory": {"config": {"level": 2}},  # issue 48: a level picked
            }
        },
    )
    at_level = result.output_for_node("ap_trajectory")
    assert at_level.n_clusters == 2 and at_level.params["preference_mode"] == "level"
    assert at_level.params["level"] == 2
    ap = result.output_for_node("ap_dmp")
    choice = result.output_for_node("preference_sweep_dmp").silhouette
    assert ap.params["preference"] == "silhouette"
    assert ap.params["preference_mode"] == "silhouette"
    assert ap.params["preference_value"] == choice.preference
    assert ap.n_clusters == choice.n_clusters
    client = mlflow.tracking.MlflowClient(tracking_uri=store["uri"])
    logged = client.get_run(ap.mlflow_run_id).data
    assert logged.params["preference_mode"] == "silhouette"
    assert logged.metrics["silhouette"] == pytest.approx(choice.silhouette)


def test_hmm_similarity_keeps_the_unscaled_distances_for_the_other_scaling(full_run):
    """experiments_hmm's eq. (4) rows come from the distances hmm_similarity kept, which are
    those a fresh similarity with ``scaling: none`` samples (same seeds), and scaling them
    gives the matrix the clusterings used."""
    from dataclasses import replace

    from motion.models import MODEL_BY_ID
    from motion.models.hmm.distance import scale_distances
    from motion.settings import HMMDistanceSettings

    similarity = full_run.output_for_node("hmm_similarity")
    settings = HMMDistanceSettings(
        **{k: similarity.settings[k] for k in HMMDistanceSettings.names()}
    )
    assert settings.scaling == "self-tuning"
    fresh = (
        MODEL_BY_ID["hmm"]
        .similarity(
            full_run.output_for_node("hmm_models"),
            similarity.segments,
            replace(settings, scaling="none"),
        )
        .matrix
    )
    np.testing.assert_allclose(-similarity.unscaled_distances, fresh)
    np.testing.assert_allclose(
        -scale_distances(similarity.unscaled_distances, "self-tuning"), similarity.matrix
    )
    rows = full_run.output_for_node("experiments_hmm").rows
    assert set(rows["features"]) == {"hmm, self-tuning", "hmm, none"}

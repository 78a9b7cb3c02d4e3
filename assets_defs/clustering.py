"""The clustering assets: Affinity Propagation and the paper's baselines, in parallel on the same
similarity (and, for Ward and K-means, the same feature vectors).

Built by factories so that each motion model (``dmp``, later ``hmm``) gets the same set of
assets, named ``<algorithm>_<model>``. Baselines are cut at the number of clusters AP found
(the paper's comparison) unless ``n_clusters`` is set.
"""

import time

import dagster as dg
import numpy as np
from pydantic import Field

from motion import baselines
from motion.affinity import affinity_propagation
from motion.capture import Dataset
from motion.dmp import feature_matrix
from motion.segmentation import Segment
from pipelines.config import APConfig
from pipelines.partitions import datasets
from pipelines.reporting import ClusteringRun, report_clustering, true_labels
from pipelines.resources import MLflowTracking


class BaselineConfig(dg.Config):
    n_clusters: int = Field(default=0, description="clusters to cut at; 0 = as many as AP found")


class RestartsConfig(BaselineConfig):
    n_runs: int = Field(default=50, description="random restarts; the best one is kept")
    seed: int = Field(default=0)


class KMeansConfig(RestartsConfig):
    init: str = Field(default="k-means++", description="'k-means++' or 'random'")


def model_params(models: list) -> dict:
    """The settings of the motion models that shaped every clustering on them."""
    first = models[0]
    return {"n_basis": first.n_basis, "ridge": first.ridge, "n_segments": len(models)}


def _cut_at(config: BaselineConfig, ap_run: ClusteringRun) -> int:
    return config.n_clusters if config.n_clusters > 0 else max(ap_run.n_clusters, 1)


def ap_asset(model: str) -> dg.AssetsDefinition:
    @dg.asset(
        name=f"ap_{model}",
        partitions_def=datasets,
        group_name=model,
        ins={
            "similarity": dg.AssetIn(f"{model}_similarity"),
            "models": dg.AssetIn(f"{model}_models"),
        },
    )
    def ap(
        context: dg.AssetExecutionContext,
        config: APConfig,
        mlflow: MLflowTracking,
        capture: Dataset,
        segments: list[Segment],
        models: list,
        similarity: np.ndarray,
    ) -> ClusteringRun:
        """Affinity Propagation (the project's engine) on the similarity matrix."""
        options = config.options(capture)
        start = time.perf_counter()
        result = affinity_propagation(similarity, **options)
        seconds = time.perf_counter() - start
        if not result.converged:
            context.log.warning(
                f"AP did not converge in {result.n_iter} iterations ({result.n_clusters} "
                "exemplars at the last one); raise damping or max_iter"
            )
        return report_clustering(
            context,
            mlflow,
            model=model,
            algorithm="ap",
            params={
                **options,
                "preference_value": float(result.preference[0]),
                **model_params(models),
            },
            labels=result.labels,
            exemplars=result.exemplars,
            n_iter=result.n_iter,
            converged=result.converged,
            seconds=seconds,
            segments=segments,
            channels=capture.channels,
            similarity=similarity,
            details={"net_similarity": result.net_similarity},
            extra_metrics={"net_similarity": result.net_similarity},
        )

    return ap


def hac_asset(model: str, method: str) -> dg.AssetsDefinition:
    @dg.asset(
        name=f"hac_{method}_{model}",
        partitions_def=datasets,
        group_name=model,
        ins={
            "similarity": dg.AssetIn(f"{model}_similarity"),
            "models": dg.AssetIn(f"{model}_models"),
            "ap_run": dg.AssetIn(f"ap_{model}"),
        },
    )
    def hac(
        context: dg.AssetExecutionContext,
        config: BaselineConfig,
        mlflow: MLflowTracking,
        capture: Dataset,
        segments: list[Segment],
        models: list,
        similarity: np.ndarray,
        ap_run: ClusteringRun,
    ) -> ClusteringRun:
        """Hierarchical agglomerative clustering, cut at AP's number of clusters."""
        n_clusters = _cut_at(config, ap_run)
        start = time.perf_counter()
        if method == "ward":  # Ward needs Euclidean vectors: the DMP weights themselves
            clustering = baselines.hac(method, n_clusters, features=feature_matrix(models))
        else:
            clustering = baselines.hac(method, n_clusters, distances=-similarity)
        seconds = time.perf_counter() - start
        truth = true_labels(segments)
        levels = []
        if truth is not None:
            levels = baselines.levels_matching(clustering.details["linkage"], truth)
        return report_clustering(
            context,
            mlflow,
            model=model,
            algorithm=f"hac-{method}",
            params={
                "method": method,
                "n_clusters": n_clusters,
                "exact_levels": levels,
                **model_params(models),
            },
            labels=clustering.labels,
            exemplars=None,
            n_iter=None,
            converged=None,
            seconds=seconds,
            segments=segments,
            channels=capture.channels,
            similarity=similarity,
            details={"exact_levels": levels},
            extra_metrics={"exact_level": float(bool(levels)) if truth is not None else None},
        )

    return hac


def kmeans_asset(model: str) -> dg.AssetsDefinition:
    @dg.asset(
        name=f"kmeans_{model}",
        partitions_def=datasets,
        group_name=model,
        ins={
            "similarity": dg.AssetIn(f"{model}_similarity"),
            "models": dg.AssetIn(f"{model}_models"),
            "ap_run": dg.AssetIn(f"ap_{model}"),
        },
    )
    def kmeans(
        context: dg.AssetExecutionContext,
        config: KMeansConfig,
        mlflow: MLflowTracking,
        capture: Dataset,
        segments: list[Segment],
        models: list,
        similarity: np.ndarray,
        ap_run: ClusteringRun,
    ) -> ClusteringRun:
        """K-means on the feature vectors, best of n_runs restarts."""
        n_clusters = _cut_at(config, ap_run)
        start = time.perf_counter()
        clustering = baselines.kmeans(
            feature_matrix(models),
            n_clusters,
            n_runs=config.n_runs,
            init=config.init,
            seed=config.seed,
        )
        seconds = time.perf_counter() - start
        return report_clustering(
            context,
            mlflow,
            model=model,
            algorithm="kmeans",
            params={
                "n_clusters": n_clusters,
                "n_runs": config.n_runs,
                "init": config.init,
                "seed": config.seed,
                **model_params(models),
            },
            labels=clustering.labels,
            exemplars=None,
            n_iter=clustering.n_iter,
            converged=clustering.converged,
            seconds=seconds,
            segments=segments,
            channels=capture.channels,
            similarity=similarity,
            details=clustering.details,
            extra_metrics={"inertia": clustering.details["inertia"]},
        )

    return kmeans


def kmedoids_asset(model: str) -> dg.AssetsDefinition:
    @dg.asset(
        name=f"kmedoids_{model}",
        partitions_def=datasets,
        group_name=model,
        ins={
            "similarity": dg.AssetIn(f"{model}_similarity"),
            "models": dg.AssetIn(f"{model}_models"),
            "ap_run": dg.AssetIn(f"ap_{model}"),
        },
    )
    def kmedoids(
        context: dg.AssetExecutionContext,
        config: RestartsConfig,
        mlflow: MLflowTracking,
        capture: Dataset,
        segments: list[Segment],
        models: list,
        similarity: np.ndarray,
        ap_run: ClusteringRun,
    ) -> ClusteringRun:
        """K-medoids (PAM) on the distances -S, best of n_runs restarts; exemplars = medoids."""
        n_clusters = _cut_at(config, ap_run)
        start = time.perf_counter()
        clustering = baselines.kmedoids(
            -similarity, n_clusters, n_runs=config.n_runs, seed=config.seed
        )
        seconds = time.perf_counter() - start
        return report_clustering(
            context,
            mlflow,
            model=model,
            algorithm="kmedoids",
            params={
                "n_clusters": n_clusters,
                "n_runs": config.n_runs,
                "seed": config.seed,
                **model_params(models),
            },
            labels=clustering.labels,
            exemplars=clustering.exemplars,
            n_iter=clustering.n_iter,
            converged=clustering.converged,
            seconds=seconds,
            segments=segments,
            channels=capture.channels,
            similarity=similarity,
            details=clustering.details,
            extra_metrics={"inertia": clustering.details["inertia"]},
        )

    return kmedoids


def clustering_assets(model: str) -> list[dg.AssetsDefinition]:
    """AP and every baseline for one motion model."""
    return [
        ap_asset(model),
        *(hac_asset(model, method) for method in baselines.HAC_METHODS),
        kmeans_asset(model),
        kmedoids_asset(model),
    ]

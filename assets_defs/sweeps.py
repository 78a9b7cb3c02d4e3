"""preference_sweep_<model>: how AP's answer depends on the preference (the paper's sweep)."""

import time
from dataclasses import asdict, replace

import dagster as dg
import numpy as np
from pydantic import Field

from assets_defs.config import ResearchFields, ap_options, research_subset, settings_config
from assets_defs.partitions import datasets
from motion.ap.engine import affinity_propagation, all_alike
from motion.ap.label_free import exemplars_of, levels
from motion.ap.sweep import PreferenceSweep, sweep_preferences
from motion.ap.target_k import merge_tree
from motion.settings import SWEEP_POINTS, APSettings
from motion.similarity.matrices import Similarity
from reports import plots
from reports.clustering_runs import features_tag, segment_map_figure
from reports.metadata import plot_entries, run_link
from resources.mlflow_tracking import MLflowTracking


class _SweepFields(ResearchFields):
    """The preference sweep: AP over a log-spaced grid of preferences."""

    n_points: int = Field(
        default=SWEEP_POINTS, ge=2, description="preferences in the log-spaced grid"
    )


SweepConfig = settings_config("SweepConfig", APSettings, base=_SweepFields, exclude=("preference",))


def preference_sweep_asset(model: str) -> dg.AssetsDefinition:
    @dg.asset(
        name=f"preference_sweep_{model}",
        partitions_def=datasets,
        group_name=model,
        ins={"similarity": dg.AssetIn(f"{model}_similarity")},
    )
    def sweep(
        context: dg.AssetExecutionContext,
        config: SweepConfig,
        mlflow: MLflowTracking,
        similarity: Similarity,
    ) -> PreferenceSweep:
        """Number of clusters over a grid of preferences, and the stable ranges of that number
        (a :class:`motion.ap.sweep.PreferenceSweep`); above ``research_sample`` segments, on a
        seeded sample of them."""
        options = ap_options(config, similarity, model)
        sample = research_subset(context, config, similarity)
        similarity = sample.similarity
        S = similarity.matrix
        alike = all_alike(S)
        if alike is not None:
            context.log.warning(
                f"all {len(S)} segments are alike (every {model} distance is "
                f"{-alike:g}): they form one group, and there is no preference to sweep"
            )
        with mlflow.nested_run(
            context,
            run_name=f"ap-sweep · {model}",
            tags={"model": model, "algorithm": "ap-sweep", "features": features_tag(model)},
        ) as run_id:
            start = time.perf_counter()
            result = sweep_preferences(
                S, config.n_points, similarity.true_labels, context.log.info, **options
            )
            result = replace(result, segment_indices=sample.indices)
            seconds = time.perf_counter() - start
            context.log.info(f"swept {len(result.grid)} preferences in {seconds:.1f} s")
            fig = plots.sweep_curve(
                result.table["preference"].to_numpy(),
                result.table["n_clusters"].to_numpy(),
                f"preference sweep · {model} · {context.partition_key}",
                marks=[(name, info.preference) for name, info in result.named.items()]
                + _default_mark(similarity, model),
            )
            image = plots.png_bytes(fig)  # rendered once, for MLflow and Dagster alike
            plots.close(fig)
            params = {**options, **similarity.settings, **sample.params}
            params["n_points"] = config.n_points
            found = levels(result)
            maps = _level_maps(similarity, result, found, f"{model} · {context.partition_key}")
            merging = _merging_dendrogram(similarity, result, options, model, context.partition_key)
            if merging is not None:
                maps["merging.png"] = merging
            _log_sweep(mlflow, run_id, result, image, seconds, params, found, maps)
            map_entries = {}
            for artifact, image in maps.items():
                name = artifact.removesuffix(".png")
                map_entries.update(plot_entries(mlflow, run_id, name, artifact, image, name))
            context.add_output_metadata(
                {
                    **_sweep_metadata(result, seconds),
                    "levels": dg.MetadataValue.md(_levels_markdown(found)),
                    **map_entries,
                    **sample.metadata,
                    "mlflow_run_id": run_id,
                    **run_link(mlflow, run_id),
                    **plot_entries(mlflow, run_id, "plot", "sweep.png", image, "preference sweep"),
                }
            )
        return result

    return sweep


# the widest levels drawn as maps of the segments (sweep asset and MLflow run)
LEVEL_MAPS = 3
MERGING_MAX_LEAVES = 80  # exemplars a dendrogram of their merging can show legibly


def _levels_markdown(found, at_most: int = 10) -> str:
    """The ``at_most`` widest levels as a Markdown table."""
    if found.empty:
        return "no level with 2 .. n/2 clusters"
    return found.head(at_most).to_markdown(index=False, floatfmt=".4g")


def _level_maps(similarity: Similarity, result: PreferenceSweep, found, title: str) -> dict:
    """{"level_<K>_map.png": PNG} for the LEVEL_MAPS widest levels: the map of the segments
    (classical MDS of S) coloured by AP's clusters at that level."""
    if result.labels is None or not similarity.dense:
        return {}
    S = similarity.matrix
    preferences = result.table["preference"].to_numpy()
    maps = {}
    for level in found.head(LEVEL_MAPS).to_dict("records"):
        point = int(np.searchsorted(preferences, level["preference"]))
        labels = np.asarray(result.labels[point])
        k = int(level["n_clusters"])
        _, image = segment_map_figure(
            similarity.segments,
            labels,
            exemplars_of(S, labels),
            S,
            f"level {k} ({level['grid_points']} grid points) · {title}",
        )
        maps[f"level_{k}_map.png"] = image
    return maps


def _merging_dendrogram(similarity: Similarity, result, options, model: str, dataset: str):
    """The merging of AP's exemplars at the median preference down to one group (R apcluster's
    aggExCluster, motion.ap.target_k.merge_tree) as a dendrogram (PNG), where there are 2 .. 80
    exemplars to draw; else None."""
    if not similarity.dense or not 2 <= result.median.n_clusters <= MERGING_MAX_LEAVES:
        return None
    S = similarity.matrix
    ap = affinity_propagation(S, preference=result.median.preference, **options)
    tree = merge_tree(S, ap.labels, ap.exemplars)
    sizes = np.bincount(ap.labels, minlength=len(ap.exemplars))
    names = []
    for k, e in enumerate(ap.exemplars):  # id (members[, the exemplar's true label])
        segment = similarity.segments[int(e)]
        label = "" if segment.label is None else f", {segment.label}"
        names.append(f"{segment.segment_id} ({sizes[k]}{label})")
    title = f"AP's {len(names)} exemplars at the median, merged · {model} · {dataset}"
    fig = plots.exemplar_dendrogram(tree, names, title)
    image = plots.png_bytes(fig)
    plots.close(fig)
    return image


def _log_sweep(
    mlflow, run_id: str, result: PreferenceSweep, image, seconds: float, params: dict, found, maps
):
    """The sweep's MLflow run: its settings and grid, the counts at the named preferences and
    the label-free choice, the tables (the levels among them), the curve and the levels'
    maps."""
    grid = result.grid
    choice = result.silhouette
    mlflow.log_values(
        run_id,
        params={**params, "grid_low": float(grid[0]), "grid_high": float(grid[-1])},
        metrics={
            "seconds": seconds,
            "n_ranges": len(result.ranges),
            "median_n_clusters": result.median.n_clusters,
            "min_n_clusters": result.min.n_clusters,
            **(
                {
                    "silhouette_n_clusters": choice.n_clusters,
                    "silhouette_preference": choice.preference,
                    "silhouette": choice.silhouette,
                    "silhouette_stability": choice.stability,
                }
                if choice is not None
                else {}
            ),
        },
        artifacts={
            "sweep.csv": result.table,
            "ranges.csv": result.ranges,
            "levels.csv": found,
            "sweep.png": image,
            **maps,
        },
    )


def _sweep_metadata(result: PreferenceSweep, seconds: float) -> dict:
    """The sweep asset's metadata: the stable ranges and the named and label-free choices."""
    return {
        "stable_ranges": dg.MetadataValue.md(result.ranges.to_markdown(index=False)),
        "median_preference": dg.MetadataValue.json(asdict(result.median)),
        "min_preference": dg.MetadataValue.json(asdict(result.min)),
        "silhouette_preference": dg.MetadataValue.json(
            asdict(result.silhouette) if result.silhouette is not None else None
        ),
        "seconds": round(seconds, 3),
    }


def _default_mark(similarity: Similarity, model: str) -> list[tuple[str, float]]:
    """The data set's default preference as a plot mark, when it is a number."""
    try:
        return [("default", float(similarity.default("preference", None, model)))]
    except (TypeError, ValueError):
        return []

"""The clustering assets: Affinity Propagation and the baselines of the registry
(:mod:`motion.baselines.registry`), in parallel on the same similarity (and, for Ward and K-means,
the same feature vectors).

One factory builds every clustering asset ``<name>_<model>`` for a motion model (``dmp``, and the
``hmm`` branch): it loads the common inputs, times the clustering function, and hands the
outcome to :func:`reports.clustering_runs.report_clustering`. Baselines are cut at the number of
clusters AP found (the paper's comparison) unless ``n_clusters`` is set.
"""

import time
from collections.abc import Callable
from contextlib import contextmanager, nullcontext
from dataclasses import dataclass, field, replace

import dagster as dg
import numpy as np

from assets_defs.config import BASELINE_CONFIGS, APConfig, APDistanceConfig, BaselineConfig
from assets_defs.partitions import datasets
from motion.ap.engine import RAMP_ITERATIONS, affinity_propagation_for_size, all_alike
from motion.ap.label_free import levels
from motion.ap.leveraged_plan import plan_leveraged_ap, run_leveraged_ap
from motion.ap.sweep import merged_by_silhouette, preference_for_size
from motion.baselines import registry as algorithms
from motion.baselines.registry import Baseline
from motion.library.build import level_preference
from motion.settings import (
    LEVERAGED_PER_CLUSTER,
    LEVERAGED_SEED,
    APSettings,
)
from motion.similarity.matrices import Similarity
from motion.similarity.memory import (
    MemoryBudgetError,
    fits,
    over_budget,
)
from reports.clustering_runs import (
    ClusteringRun,
    features_tag,
    report_clustering,
    report_skipped,
)
from resources.ap_messages import APMessageStore
from resources.distance_workers import step_distance_runner
from resources.mlflow_tracking import PARENT_TAG, MLflowTracking
from resources.stored_values import OPTIONAL_INPUT


@dataclass
class Inputs:
    """What a clustering function gets: the model's similarity (S, the segments, the feature
    vectors where the model has them, the settings behind S) and AP's run (for the number of
    clusters to cut at)."""

    similarity: Similarity
    ap_run: ClusteringRun | None
    message_store: APMessageStore | None = None

    @property
    def model(self) -> str:
        return self.similarity.model


@dataclass
class Outcome:
    """What a clustering function returns; ``params`` are its own settings."""

    labels: np.ndarray
    params: dict
    exemplars: np.ndarray | None = None
    n_iter: int | None = None
    converged: bool | None = None
    details: dict = field(default_factory=dict)
    metrics: dict = field(default_factory=dict)


def cut_at(config: BaselineConfig, inputs: Inputs) -> int:
    return config.n_clusters if config.n_clusters > 0 else max(inputs.ap_run.n_clusters, 1)


def run_ap(context, config: APConfig, inputs: Inputs) -> Outcome:
    """AP, warm-started from the last run's messages when the settings are the same (only
    segments that are new start from zero: incremental AP); leveraged AP
    (:func:`leveraged_ap_outcome`) when dense AP's arrays exceed the memory budget, or when dense
    AP at a size-scaled preference fails (does not converge, or makes every segment an
    exemplar). Dense AP at a size-scaled preference that goes degenerate starts again with a
    ramped preference first (:func:`motion.ap.engine.affinity_propagation_for_size`)."""
    similarity = inputs.similarity
    if not similarity.dense or not fits("ap", len(similarity)):
        if config.level:
            raise dg.Failure(
                f"ap_{inputs.model}: level {config.level} needs the dense similarity and a "
                f"sweep of it; at {len(similarity):,} segments AP runs leveraged: give a "
                "preference instead"
            )
        return leveraged_ap_outcome(context, config, inputs)
    ap = config.settings(APSettings, similarity, inputs.model)
    if config.level:
        if not 1 <= config.level <= len(similarity):
            raise dg.Failure(
                f"ap_{inputs.model}: level {config.level}: the data set has "
                f"{len(similarity)} segments"
            )
        value = level_preference(similarity.matrix, config.level, ap)
        context.log.info(
            f"level {config.level}: preference {value:.4g} (its widest run in the sweep)"
        )
        ap = replace(ap, preference=value)
    options = ap.params()
    ids = similarity.segment_ids
    S = similarity.matrix
    alike = all_alike(S)
    if alike is not None:
        context.log.warning(
            f"all {len(ids)} segments are alike (every distance is {-alike:g}): one group at "
            f"any preference up to {alike:g}"
        )
    sized = preference_for_size(
        len(S), lambda idx: S if idx is None else S[np.ix_(idx, idx)], ap.preference, **ap.options()
    )
    value, choice = sized.value, sized.choice
    if sized.sample is not None:
        context.log.info(sized.describe(ap.preference))
    if choice is not None:
        context.log.info(
            f"preference 'silhouette': {choice.preference:.4g} ({choice.n_clusters} clusters, "
            f"silhouette {choice.silhouette:.3f}, the same count over {choice.range_points} of "
            f"{choice.n_points} sweep points, resampled ARI {choice.stability:.3f})"
        )
    result, warm = _ap_with_saved_messages(
        inputs.message_store,
        f"ap_{inputs.model}",
        context.partition_key,
        {**options, **similarity.settings},
        ids,
        S,
        {**options, "preference": value},
        config.incremental,
        sized.scale,
    )
    if result.restarted_after is not None:
        context.log.info(
            f"dense AP at the size-scaled preference {value:.4g} went degenerate (most "
            f"segments exemplars in its first {result.restarted_after} iterations): started "
            f"again with the preference ramped from the sample's {value / sized.scale:.4g} to "
            f"{value:.4g} over {RAMP_ITERATIONS} iterations: {result.n_iter} iterations, "
            f"{result.n_clusters} clusters"
        )
        warm = None  # the restart began from zero messages: the answer owes nothing to them
    if warm:
        context.log.info(
            f"warm start from the last run's messages ({warm[1]} of {len(ids)} "
            f"segments carried over): {result.n_iter} iterations"
        )
    if sized.sample is not None and (not result.converged or result.n_clusters == len(S)):
        # A preference scaled far below every similarity can leave AP with every segment its
        # own exemplar, oscillating (dtw at 10,008 blocks segments: 10,008 "groups" after both
        # runs; trajectory: 818 s); leveraged AP keeps the best of its rounds (docs/usage.md,
        # "The same groups at any size").
        state = "did not converge" if not result.converged else "made every segment an exemplar"
        context.log.warning(
            f"dense AP at the size-scaled preference {value:.4g} {state} ({result.n_clusters} "
            f"exemplars of {len(S):,} segments): leveraged AP instead, the best of its rounds"
        )
        # the value dense AP had, not chosen again ('merged': leveraged AP says it runs unmerged)
        chosen = None if ap.preference == "merged" else value
        return leveraged_ap_outcome(context, config, inputs, why=f"dense AP {state}", chosen=chosen)
    _warn_about_convergence(context, result, ap.damping)
    merged = None
    if ap.preference == "merged":
        merged = merged_by_silhouette(S, result)
        result = merged.result
        context.log.info(
            f"preference 'merged': AP's {merged.merged_from} clusters at the median merged to "
            f"{merged.n_clusters} (the highest silhouette, {merged.silhouette:.3f})"
        )
    return _dense_outcome(result, ap, config, warm, choice, merged, sized.scale)


def _dense_outcome(
    result, ap: APSettings, config: APConfig, warm, choice, merged, scale: float = 1.0
) -> Outcome:
    """Dense AP's outcome: its settings and how the preference was chosen (``choice`` the
    silhouette choice, ``merged`` the merging, where those modes ran; ``scale`` the size
    factor of a preference chosen on a sample), the warm start and the adaptive retry, in
    params, details and metrics."""
    return Outcome(
        labels=result.labels,
        params={
            **ap.params(),
            "preference_value": float(result.preference[0]),
            # which rule chose the value: the mode ('median', 'silhouette', ...) or 'given'
            "preference_mode": "level" if config.level else ap.preference_mode,
            "level": config.level,
            # n / the sample the label-free rule saw above PREFERENCE_SAMPLE segments, else 1
            "preference_scale": round(scale, 6),
            "warm_start": bool(warm),
            "incremental": config.incremental,
            "retried_adaptive": result.retried,
            "final_damping": result.damping,
            "ap_engine": "dense",
            # dense AP went degenerate and started again with a ramped preference
            "ramped_restart": result.restarted_after is not None,
        },
        exemplars=result.exemplars,
        n_iter=result.n_iter,
        converged=result.converged,
        details={
            "net_similarity": result.net_similarity,
            "warm_start": bool(warm),
            "oscillation_period": result.oscillation_period,
            "retried_adaptive": result.retried,
        },
        metrics={
            "net_similarity": result.net_similarity,
            "warm_started_segments": warm[1] if warm else 0,
            **(
                {
                    "silhouette": choice.silhouette,
                    "silhouette_range_points": choice.range_points,
                    "silhouette_stability": choice.stability,
                }
                if choice is not None
                else {}
            ),
            **(
                {"silhouette": merged.silhouette, "merged_from": merged.merged_from}
                if merged is not None
                else {}
            ),
        },
    )


def leveraged_ap_outcome(
    context, config: APConfig, inputs: Inputs, why: str | None = None, chosen: float | None = None
) -> Outcome:
    """Leveraged AP (:mod:`motion.ap.leveraged_plan`) for a data set whose dense AP exceeds the
    memory budget, or whose similarity holds candidate pairs, or (``why``) where dense AP at a
    size-scaled preference failed (``chosen``: that preference's value, not chosen again):
    planned and run in ``motion/``, logged here, and said in the params (``ap_engine``:
    leveraged) and the note. No warm start: the saved messages are dense AP's."""
    similarity = inputs.similarity
    ap = config.settings(APSettings, similarity, inputs.model)
    at = ap if chosen is None else replace(ap, preference=chosen)
    try:
        plan = plan_leveraged_ap(similarity, at, f"ap_{inputs.model}", why=why)
    except MemoryBudgetError as error:
        raise dg.Failure(description=str(error)) from None
    for level, line in plan.log:
        getattr(context.log, level)(line)
    where = nullcontext()
    if not similarity.dense and hasattr(config, "scheduler_address"):
        # the columns' distances (HMM, DTW) on the Dask cluster of the config, where one is given
        where = _pairs_computed_by(context, config, similarity.matrix)
    with where:
        run = run_leveraged_ap(similarity, plan, ap)
    result, note = run.result, run.note
    context.log.info(f"{note} in {run.seconds:.1f} s")
    context.log.info(
        f"{note}: candidates and exemplars per round "
        + ", ".join(f"{r.n_candidates}/{r.n_exemplars}" for r in run.rounds)
    )
    _warn_about_convergence(context, result, ap.damping)
    return Outcome(
        labels=result.labels,
        params={
            **{key: ap.params()[key] for key in ("damping", "max_iter", "convergence_iter")},
            "preference_value": run.preference,
            "preference_mode": ap.preference_mode,
            "warm_start": False,
            "incremental": config.incremental,
            "retried_adaptive": False,
            "final_damping": ap.damping,
            "ap_engine": "leveraged",
            "ramped_restart": False,
            "leveraged_candidates": run.candidates,
            "leveraged_rounds": len(run.rounds),
            "leveraged_per_cluster": LEVERAGED_PER_CLUSTER,
            "leveraged_seed": LEVERAGED_SEED,
        },
        exemplars=result.exemplars,
        n_iter=result.n_iter,
        converged=result.converged,
        details={"net_similarity": result.net_similarity, "warm_start": False, "note": note},
        metrics={"net_similarity": result.net_similarity, "warm_started_segments": 0},
    )


@contextmanager
def _pairs_computed_by(context, config: APDistanceConfig, source):
    """While the block runs, the big asks of the candidate pairs ``source`` go to the Dask
    cluster of ``config``'s ``scheduler_address`` (else ``DASK_SCHEDULER_ADDRESS``); none: here."""
    with step_distance_runner(
        config.scheduler_address, context.log.info, "candidate-pair columns computed"
    ) as runner:
        with source.computed_by(runner):
            yield


def _ap_with_saved_messages(
    store, asset, partition, settings, ids, S, options, incremental, scale: float = 1.0
):
    """AP on ``S``, warm-started from ``store``'s messages of the last run with the same
    ``settings`` (the settings behind S are among them, so a change never reuses a file; the
    store also compares S itself), saving this run's; ``scale`` the size factor of a preference
    chosen on a sample (:func:`motion.ap.engine.affinity_propagation_for_size`). Returns
    (result, warm start or None)."""
    warm = None
    if store is not None:
        warm = store.warm_start(asset, partition, settings, ids, S, incremental)
    result = affinity_propagation_for_size(
        S,
        scale=scale,
        **options,
        init_messages=warm[0] if warm else None,
        return_messages=store is not None,
    )
    if store is not None:
        store.save(asset, partition, settings, ids, S, result.messages, result.converged)
    return result, warm


def _warn_about_convergence(context, result, damping: float) -> None:
    if result.retried:
        context.log.warning(
            f"AP did not converge at damping {damping}; repeated with adaptive damping: "
            + (
                f"converged at damping {result.damping:g} in {result.n_iter} iterations"
                if result.converged
                else "did not converge either"
            )
        )
    if not result.converged:
        context.log.warning(
            f"AP did not converge in {result.n_iter} iterations ({result.n_clusters} "
            "exemplars at the last one): the result is marked non-converged everywhere it is "
            "used; raise max_iter or damping"
        )


def baseline_runner(baseline: Baseline) -> Callable[..., Outcome]:
    """Run a registry baseline cut at AP's number of clusters (or ``n_clusters``), with what
    its record says the result has to say (:attr:`motion.baselines.registry.Baseline.report`)."""

    def run(context, config: BaselineConfig, inputs: Inputs) -> Outcome:
        n_clusters = cut_at(config, inputs)
        chosen = config.settings(baseline.settings, inputs.similarity, inputs.model)
        similarity = inputs.similarity
        if similarity.dense:
            given = algorithms.Inputs.from_similarity(similarity.matrix, similarity.features)
        else:  # candidate pairs: only a baseline that reads the features alone runs
            given = algorithms.Inputs(None, similarity.features)
        clustering = baseline.cluster(given, n_clusters, chosen)
        report = baseline.report(
            clustering,
            chosen,
            similarity.true_labels,
            lambda other: baseline.cluster(given, n_clusters, other),
        )
        params = {"n_clusters": n_clusters, **chosen.params(), **report.params}
        details, metrics = report.details, report.metrics
        return Outcome(
            labels=clustering.labels,
            params=params,
            exemplars=clustering.exemplars,
            n_iter=clustering.n_iter,
            converged=clustering.converged,
            details=details,
            metrics=metrics,
        )

    return run


def clustering_asset(
    model: str,
    name: str,
    algorithm: str,
    config_type: type[dg.Config],
    run: Callable[..., Outcome],
    description: str,
    baseline: Baseline | None = None,
) -> dg.AssetsDefinition:
    """Asset ``<name>_<model>`` running ``run(context, config, inputs)`` on the model's
    similarity and reporting it. Every clustering but AP (``baseline`` None) also reads
    ``ap_<model>`` for its cluster count, and is held to its record's memory figure."""
    ins = {"similarity": dg.AssetIn(f"{model}_similarity")}
    if name != "ap":
        ins["ap_run"] = dg.AssetIn(f"ap_{model}")
    else:  # the levels the sweep finds stable, shown beside AP's answer when it is stored
        ins["sweep"] = dg.AssetIn(f"preference_sweep_{model}", metadata={OPTIONAL_INPUT: True})

    @dg.asset(
        name=f"{name}_{model}",
        partitions_def=datasets,
        group_name=model,
        ins=ins,
        description=description,
    )
    def clustering(
        context: dg.AssetExecutionContext,
        config: config_type,
        mlflow: MLflowTracking,
        ap_messages: APMessageStore,
        similarity: Similarity,
        **upstream,
    ) -> ClusteringRun:
        too_big = _why_skipped(f"{name}_{model}", baseline, similarity)
        inputs = Inputs(similarity, upstream.get("ap_run"), ap_messages if name == "ap" else None)
        tags = {
            "model": model,
            "algorithm": algorithm,
            "features": features_tag(model),
            PARENT_TAG: "clustering",
        }
        if too_big is not None:
            with mlflow.nested_run(context, run_name=f"{algorithm} · {model}", tags=tags) as run_id:
                return report_skipped(
                    context,
                    mlflow,
                    run_id=run_id,
                    model=model,
                    algorithm=algorithm,
                    params={**similarity.settings, "n_segments": len(similarity)},
                    n_segments=len(similarity),
                    reason=too_big,
                )
        # the MLflow run is open while the clustering runs: RUNNING, then FINISHED, FAILED or
        # KILLED as the step ends
        with mlflow.nested_run(context, run_name=f"{algorithm} · {model}", tags=tags) as run_id:
            start = time.perf_counter()
            outcome = run(context, config, inputs)
            seconds = time.perf_counter() - start
            shown = sweep_levels(upstream.get("sweep"), similarity, outcome.labels, model)
            return report_clustering(
                context,
                mlflow,
                run_id=run_id,
                model=model,
                algorithm=algorithm,
                params={**outcome.params, **similarity.settings, "n_segments": len(similarity)},
                labels=outcome.labels,
                exemplars=outcome.exemplars,
                n_iter=outcome.n_iter,
                converged=outcome.converged,
                seconds=seconds,
                segments=similarity.segments,
                channels=similarity.channels,
                similarity=similarity.matrix,
                details=outcome.details,
                extra_metrics=outcome.metrics,
                note=_note(context, config, inputs, outcome),
                with_map=name == "ap",
                every_plot=name == "ap",  # the baselines: one plot each
                extra_metadata=shown.metadata,
                extra_artifacts=shown.artifacts,
            )

    return clustering


@dataclass
class SweepLevels:
    """What AP's asset shows of its sweep's levels: Dagster ``metadata`` and MLflow
    ``artifacts`` (both empty without a sweep of this similarity)."""

    metadata: dict = field(default_factory=dict)
    artifacts: dict = field(default_factory=dict)


LEVELS_SHOWN = 10  # the widest levels in ap_<model>'s metadata (levels.csv holds them all)


def sweep_levels(sweep, similarity: Similarity, labels: np.ndarray, model: str) -> SweepLevels:
    """The stable levels of ``sweep`` (preference_sweep_<model>'s value, or None when it is not
    stored), each marked whether it is AP's answer (``labels``, (n,)): when the sweep is of
    this very similarity; a sweep of a research sample or of an older similarity says so."""
    if sweep is None:
        return SweepLevels()
    where = f"preference_sweep_{model}"
    if not similarity.dense or not sweep.is_of(similarity.matrix):
        why = "a research sample" if sweep.segment_indices is not None else "another similarity"
        return SweepLevels({"levels": f"{where} holds the levels of {why}: see that asset"})
    found = levels(sweep)
    k = len(np.unique(labels[labels >= 0]))
    found.insert(1, "this_answer", found["n_clusters"] == k)
    text = (
        f"The levels {where} finds stable, widest first (K's widest run of grid points; maps "
        f"of the widest on that asset; `level` in this asset's config runs AP at one):\n\n"
        + found.head(LEVELS_SHOWN).to_markdown(index=False, floatfmt=".4g")
    )
    return SweepLevels({"levels": dg.MetadataValue.md(text)}, {"levels.csv": found})


def _why_skipped(step: str, baseline: Baseline | None, similarity: Similarity) -> str | None:
    """Why a baseline's ``step`` does not run, in one line (None: it runs; AP always runs,
    switching to leveraged AP over the budget, see :func:`run_ap`): its dense arrays over the
    memory budget, or a similarity of candidate pairs it cannot read."""
    if baseline is None:
        return None
    reads_features = baseline.reads_features_only and similarity.features is not None
    if not similarity.dense:
        if reads_features:  # K-means on the feature vectors: no dense matrix
            return None
        model = similarity.model
        return (
            f"{step} needs every pair of the similarity, and {model}_similarity at "
            f"n = {len(similarity):,} holds candidate pairs (its config's pairs 'all' makes "
            "the dense one)"
        )
    return over_budget(step, baseline.dense_arrays, len(similarity))


def _note(context, config, inputs: Inputs, outcome: Outcome) -> str:
    """The report's note of a clustering: the engine's own note, non-convergence, and a K
    taken from a non-converged AP (which is also logged)."""
    notes = ["not converged"] if outcome.converged is False else []
    if "note" in outcome.details:
        notes.insert(0, outcome.details.pop("note"))
    ap = inputs.ap_run
    if ap is not None and not ap.converged and getattr(config, "n_clusters", 1) == 0:
        notes.append("K from a non-converged AP")
        context.log.warning(f"cut at the {ap.n_clusters} clusters of a non-converged AP")
    return "; ".join(notes)


def clustering_assets(
    model: str, has_features: bool, distributes: bool = False
) -> list[dg.AssetsDefinition]:
    """AP and every baseline of :data:`motion.baselines.registry.BASELINES` that applies to one
    motion model: Ward and K-means need Euclidean feature vectors, so a model without them
    (``has_features`` False) gets the others, on its precomputed distances. A model that
    ``distributes`` its distances gets ``scheduler_address`` in AP's config (for the columns
    of candidate pairs).
    """
    ap = clustering_asset(
        model,
        "ap",
        "ap",
        APDistanceConfig if distributes else APConfig,
        run_ap,
        "Affinity Propagation (the project's engine) on the similarity matrix.",
    )
    return [ap] + [
        clustering_asset(
            model,
            baseline.stem,
            baseline.id,
            BASELINE_CONFIGS[baseline.settings],
            baseline_runner(baseline),
            f"{baseline.description}, cut at AP's number of clusters.",
            baseline,
        )
        for baseline in algorithms.baselines_for(has_features)
    ]

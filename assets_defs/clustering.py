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
from dataclasses import dataclass, field

import dagster as dg
import numpy as np

from assets_defs.config import BASELINE_CONFIGS, APConfig, APDistanceConfig, BaselineConfig
from assets_defs.partitions import datasets
from motion.ap.label_free import levels
from motion.ap.policy import APOutcome, APPolicyError, cluster
from motion.baselines import registry as algorithms
from motion.baselines.registry import Baseline
from motion.baselines.sampled import baseline_on_a_sample
from motion.settings import (
    LEVERAGED_PER_CLUSTER,
    LEVERAGED_SEED,
    RESEARCH_SEED,
    APSettings,
)
from motion.similarity.matrices import Similarity
from motion.similarity.memory import (
    MemoryBudgetError,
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
    """AP by the policy of :mod:`motion.ap.policy` (dense or leveraged, the size rules, the
    fallback, merging), warm-started from the last run's messages when the settings are the
    same (only segments that are new start from zero: incremental AP); its log lines go to the
    step's log as they come, its outcome into params, details and metrics."""
    similarity = inputs.similarity
    ap = config.settings(APSettings, similarity, inputs.model)
    step = f"ap_{inputs.model}"
    warm_starts = None
    if inputs.message_store is not None:
        warm_starts = _StepMessages(
            inputs.message_store, step, context.partition_key, similarity, config.incremental
        )

    def leveraged_runs_in():
        if not similarity.dense and hasattr(config, "scheduler_address"):
            # the columns' distances (HMM, DTW) on the config's Dask cluster, where one is given
            return _pairs_computed_by(context, config, similarity.matrix)
        return nullcontext()

    try:
        outcome = cluster(
            similarity,
            ap,
            step=step,
            level=config.level,
            warm_starts=warm_starts,
            log=lambda level, line: getattr(context.log, level)(line),
            leveraged_runs_in=leveraged_runs_in,
        )
    except (APPolicyError, MemoryBudgetError) as error:
        raise dg.Failure(description=str(error)) from None
    if outcome.engine == "leveraged":
        return _leveraged_outcome(outcome, config)
    return _dense_outcome(outcome, config)


@dataclass
class _StepMessages:
    """:class:`motion.ap.policy.WarmStarts` of one step and data set: the saved messages of the
    last run with the same settings (AP's and the similarity's: a change never reuses a file;
    the store also compares S itself)."""

    store: APMessageStore
    asset: str
    partition: str
    similarity: Similarity
    incremental: bool

    def _settings(self, settings: dict) -> dict:
        return {**settings, **self.similarity.settings}

    def warm_start(self, S, settings):
        ids = self.similarity.segment_ids
        return self.store.warm_start(
            self.asset, self.partition, self._settings(settings), ids, S, self.incremental
        )

    def save(self, S, settings, messages, converged):
        ids = self.similarity.segment_ids
        self.store.save(
            self.asset, self.partition, self._settings(settings), ids, S, messages, converged
        )


def _dense_outcome(outcome: APOutcome, config: APConfig) -> Outcome:
    """Dense AP's outcome: its settings and how the preference was chosen (the silhouette
    choice, the merging, where those modes ran; the size factor of a preference chosen on a
    sample), the warm start and the adaptive retry, in params, details and metrics."""
    result, ap, merged = outcome.result, outcome.ap, outcome.merged
    preference, choice = outcome.preference, outcome.preference.choice
    warm = outcome.warm_carried is not None
    return Outcome(
        labels=result.labels,
        params={
            **ap.params(),
            "preference_value": preference.value,
            # which rule chose the value: the mode ('median', 'silhouette', ...), 'given', 'level'
            "preference_mode": preference.mode,
            "level": config.level,
            # n / the sample the label-free rule saw above PREFERENCE_SAMPLE segments, else 1
            "preference_scale": round(preference.scale, 6),
            "warm_start": warm,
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
            "warm_start": warm,
            "oscillation_period": result.oscillation_period,
            "retried_adaptive": result.retried,
        },
        metrics={
            "net_similarity": result.net_similarity,
            "warm_started_segments": outcome.warm_carried or 0,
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


def _leveraged_outcome(outcome: APOutcome, config: APConfig) -> Outcome:
    """Leveraged AP's outcome (:mod:`motion.ap.leveraged_plan`), said in the params
    (``ap_engine``: leveraged) and the note. No warm start: the saved messages are dense AP's."""
    result, ap, run = outcome.result, outcome.ap, outcome.leveraged
    return Outcome(
        labels=result.labels,
        params={
            **{key: ap.params()[key] for key in ("damping", "max_iter", "convergence_iter")},
            "preference_value": outcome.preference.value,
            "preference_mode": outcome.preference.mode,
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
        details={"net_similarity": result.net_similarity, "warm_start": False, "note": run.note},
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


def baseline_runner(baseline: Baseline) -> Callable[..., Outcome]:
    """Run a registry baseline cut at AP's number of clusters (or ``n_clusters``), with what
    its record says the result has to say (:attr:`motion.baselines.registry.Baseline.report`);
    on the research sample where its size rule says so
    (:func:`motion.baselines.registry.sampled_at`), the rest given to the nearest medoid, and
    its report on the sample."""

    def run(context, config: BaselineConfig, inputs: Inputs) -> Outcome:
        n_clusters = cut_at(config, inputs)
        chosen = config.settings(baseline.settings, inputs.similarity, inputs.model)
        similarity = inputs.similarity
        truth = similarity.true_labels
        sample = algorithms.sampled_at(baseline, len(similarity), similarity.dense)
        if sample is not None:

            def cluster(settings):
                return baseline_on_a_sample(
                    baseline, settings, n_clusters, similarity.matrix, sample
                )

            truth = None if truth is None else truth[sample]
        else:
            if similarity.dense:
                given = algorithms.Inputs.from_similarity(similarity.matrix, similarity.features)
            else:  # candidate pairs: only a baseline that reads the features alone runs
                given = algorithms.Inputs(None, similarity.features)

            def cluster(settings):
                return baseline.cluster(given, n_clusters, settings)

        clustering = cluster(chosen)
        report = baseline.report(clustering, chosen, truth, cluster)
        params = {"n_clusters": n_clusters, **chosen.params(), **report.params}
        details, metrics = report.details, report.metrics
        if sample is not None:
            params["baseline_sample"] = len(sample)
            details["note"] = "; ".join(
                [_sample_note(similarity, sample), *filter(None, [details.get("note")])]
            )
            context.log.info(f"{baseline.id}: {details['note']}")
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


def _sample_note(similarity: Similarity, sample: np.ndarray) -> str:
    """What a baseline run on the research sample says of it (its note)."""
    why = (
        f"above {algorithms.BASELINE_SAMPLE_ABOVE:,} segments"
        if similarity.dense
        else f"{similarity.model}_similarity holds candidate pairs"
    )
    if len(sample) == len(similarity):  # candidate pairs of few segments: all of them
        return f"every pair of the {len(sample):,} segments computed here: {why}"
    return (
        f"on a seeded sample of {len(sample):,} of {len(similarity):,} segments (seed "
        f"{RESEARCH_SEED}), every other segment given the cluster of its nearest sample medoid: "
        f"{why}"
    )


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
    sample = algorithms.sampled_at(baseline, len(similarity), similarity.dense)
    if sample is not None:  # on the research sample: its m x m arrays (and n K distances)
        return over_budget(step, baseline.dense_arrays, len(sample))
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

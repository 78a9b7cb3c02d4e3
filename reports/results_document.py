"""docs/results.md: the experiments of every data set as one Markdown report.

The ``results`` asset of each data set builds its :class:`ResultsSection` (Markdown, experiment
rows, restart counts, plots); the ``results_report`` asset receives the sections of all data
sets through Dagster and :func:`write_report` writes ``docs/results/<dataset>.md``,
``<dataset>.csv`` and the plots of each, and ``docs/results.md`` joining them, with a summary
and the feature-variant verdict computed from the rows (so nothing in the report is typed by
hand).
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from motion import settings as defaults
from motion.ap.label_free import CRITERIA, levels
from motion.ap.sweep import PreferenceSweep
from motion.models import MODEL_IDS
from motion.models.dmp.primitive import RIDGE
from motion.research.experiments import AP_AT_TRUE_K, AP_MEDIAN, AP_PREFIX, AT_TRUE_K, ap_row
from motion.settings import (
    HEADLINE_MARGIN,
    HEADLINE_MODEL,
    PREFERENCE_LOSS,
    PREFERENCE_WIN,
)
from reports.verdicts import (
    LABEL_FREE_LOSS,
    TIE,
    default_row,
    headline_verdict,
    label_free_headline,
    label_free_rule,
    preference_table,
    preference_verdict_per_model,
    variant_verdict,
)
from resources.locks import exclusive

LEVELS_SHOWN = 6  # the widest levels of each sweep in a data set's section
COLUMNS = ["features", "algorithm", "n_clusters", "ari", "nmi", "purity", "seconds", "note"]


def section(
    dataset: str,
    rows: pd.DataFrame,
    restarts: pd.DataFrame,
    sweeps: dict[str, PreferenceSweep],
    subsets: dict[str, pd.DataFrame],
    images: dict[str, str],
    description: str = "",
    notes: list[str] = (),
    models: Sequence[str] = (),
    consensus=None,
) -> str:
    """The Markdown section of one data set, ``models`` the ids of the motion models its run
    materialized (said in the section when given). ``rows``: the experiment rows (model, features,
    algorithm, n_clusters, ari, ...); ``sweeps``/``subsets`` per model as the sweep and
    subset assets return them; ``images`` maps a caption to a file name beside the report;
    ``notes`` what a reader must know about the data set's run (e.g. fallback HMM fits);
    ``consensus`` the model_consensus asset's ClusteringRun (None: not in the run)."""
    k = int(rows["n_true_classes"].iloc[0])
    lines = [f"## {dataset}", ""]
    if description:
        lines += [f"{description}.", ""]
    lines += [f"{int(rows['n_segments'].iloc[0])} segments, {k} true classes.", ""]
    if models:
        left_out = [model for model in MODEL_IDS if model not in models]
        lines += [
            f"Motion models in this run: {', '.join(models)}"
            + (f" (left out: {', '.join(left_out)})." if left_out else " (every model)."),
            "",
        ]
    lines += [line for note in notes for line in (f"**Note:** {note}.", "")]
    for model, table in rows.groupby("model", sort=False):
        lines += [f"### {model.upper()}", ""]
        shown = table.reindex(columns=COLUMNS).copy()
        shown["note"] = shown["note"].fillna("")  # "not converged", how K was reached
        shown["seconds"] = shown["seconds"] + table["feature_seconds"].fillna(0)
        lines += [shown.round(3).to_markdown(index=False), ""]
        paper = table[table["features"] == table["features"].iloc[0]]
        lines += _headline(paper) + [""]
        sweep = sweeps.get(model)
        if sweep is not None:
            ranges = sweep.ranges
            stable = ranges[ranges["n_points"] >= 2]
            lines += [
                f"Preference sweep ({len(sweep.table)} preferences): median "
                f"{sweep.median.preference:.4g} gives {sweep.median.n_clusters} "
                f"clusters, minimum {sweep.min.preference:.4g} gives "
                f"{sweep.min.n_clusters}."
                + (
                    " Highest silhouette (the label-free choice): "
                    f"{sweep.silhouette.preference:.4g} gives {sweep.silhouette.n_clusters} "
                    "clusters (silhouette "
                    f"{sweep.silhouette.silhouette:.3f}; the same count over "
                    f"{sweep.silhouette.range_points} of {sweep.silhouette.n_points} points; "
                    f"resampled ARI {sweep.silhouette.stability:.3f})."
                    if sweep.silhouette is not None
                    else ""
                )
                + " Stable ranges (2 or more grid points):",
                "",
                stable.round(4).to_markdown(index=False) if len(stable) else "(none)",
                "",
                "The levels, widest first (each K's widest run; `motion levels` prints them, "
                "`level: K` on the launchpad or `motion build --clusters K` builds one):",
                "",
                levels(sweep).head(LEVELS_SHOWN).round(4).to_markdown(index=False),
                "",
            ]
        subset = subsets.get(model)
        if subset is not None and len(subset):
            lines += [
                f"Subset then full: {subset['survived'].mean():.0%} of {len(subset)} random "
                f"{subset['subset_size'].iloc[0]}-segment subsets kept their clusters on the "
                f"full set; {subset['nested'].mean():.0%} differ from it only by merged "
                "clusters.",
                "",
            ]
    if consensus is not None:
        lines += [*consensus_paragraph(consensus, k), ""]
    if len(restarts):
        lines += [
            "### Restarts K-means and K-medoids need",
            "",
            restarts_paragraph(),
            "",
            restarts.round(3).to_markdown(index=False),
            "",
        ]
    for caption, name in images.items():
        lines += [f"![{caption}](results/{name})", ""]
    return "\n".join(lines)


def consensus_paragraph(consensus, k: int) -> list[str]:
    """The models' consensus (the model_consensus asset's ClusteringRun) for a data set of
    ``k`` true classes: its groups, ARI and the ARI of its tree cut at K, and its levels."""
    details = consensus.details
    ari = consensus.scores.get("ari")
    at_k = details.get("ari_at_true_k")
    found = f"{consensus.n_clusters} groups" + ("" if ari is None else f", ARI {ari:.3f}")
    cut = "" if at_k is None else f"; its tree cut at the true K ({k}): ARI {at_k:.3f}"
    lifetimes = details["lifetimes"].head(LEVELS_SHOWN)
    return [
        "### The models' consensus",
        "",
        f"Evidence accumulation over the stable levels of every model's sweep "
        f"({', '.join(details['models'])}; {consensus.params['n_partitions']} partitions), cut "
        f"where its tree lives longest: {found}{cut}. Its levels, longest-lived first "
        "(the lifetime: the span of merge heights over which the tree holds that many groups):",
        "",
        lifetimes.round(4).to_markdown(index=False),
    ]


def restarts_paragraph() -> str:
    """What the restart table's columns mean, with the counts behind them."""
    return (
        "From a pool of single-start runs (different seeds) at the true K: `p_best` is the "
        "share of single runs that reach the lowest objective found, `restarts_for_target` "
        f"the restarts after which {defaults.RESTART_TARGET * 100:g} % of best-of-r runs would"
        " reach it, and `hit_rate_at_r` the share of "
        f"{defaults.RESTART_TRIALS} repeated best-of-r trials that did. With `hits` = 1 the "
        "best may not be the optimum and the count is a lower bound."
    )


def _headline(paper: pd.DataFrame) -> list[str]:
    by_algorithm = paper.set_index("algorithm")
    ap_k = by_algorithm.loc[AP_AT_TRUE_K, "ari"]
    baselines = paper[
        paper["algorithm"].str.endswith(AT_TRUE_K) & (paper["algorithm"] != AP_AT_TRUE_K)
    ]
    best = baselines.loc[baselines["ari"].idxmax()]

    def marked(algorithm: str) -> str:
        """ " (note)" after a figure whose row carries a note, e.g. not converged."""
        note = by_algorithm["note"].get(algorithm) if "note" in by_algorithm else None
        return f" ({note})" if isinstance(note, str) and note else ""

    return [
        f"With the {paper['features'].iloc[0]} features: AP at the median preference "
        f"ARI {by_algorithm.loc[AP_MEDIAN, 'ari']:.3f} "
        f"({int(by_algorithm.loc[AP_MEDIAN, 'n_clusters'])} clusters{marked(AP_MEDIAN)}); "
        f"AP at the true K ARI {ap_k:.3f}{marked(AP_AT_TRUE_K)}, best baseline at K "
        f"{best['algorithm']} {best['ari']:.3f} "
        f"(AP {'+' if ap_k >= best['ari'] else ''}{ap_k - best['ari']:.3f})."
    ]


def label_free_rows(rows: pd.DataFrame, sweeps: dict[str, PreferenceSweep]) -> pd.DataFrame:
    """One ``ap-silhouette`` row per model whose sweep made a label-free choice: AP at the
    preference of the sweep's highest-silhouette partition, scored from the sweep's own point
    (the default features), in the experiment rows' columns."""
    new = []
    for model, sweep in sweeps.items():
        choice = sweep.silhouette
        mine = rows[rows["model"] == model]
        if choice is None or mine.empty or "ari" not in sweep.table:
            continue
        template = mine[mine["features"] == mine["features"].iloc[0]].iloc[0]
        point = sweep.table[sweep.table["preference"] == choice.preference].iloc[0]
        new.append(
            {
                **template.to_dict(),
                "algorithm": ap_row("silhouette"),
                "preference": choice.preference,
                "n_clusters": choice.n_clusters,
                "ari": point["ari"],
                "nmi": point["nmi"],
                "purity": point["purity"],
                "iterations": point["iterations"],
                "converged": bool(point["converged"]),
                "seconds": float("nan"),  # part of the sweep's
                "feature_seconds": float("nan"),
                "note": f"silhouette {choice.silhouette:.3f}; {choice.n_clusters} clusters over "
                f"{choice.range_points} of {choice.n_points} sweep points; resampled ARI "
                f"{choice.stability:.3f}",
                "silhouette": choice.silhouette,
                "stable_points": choice.range_points,
                "stability": choice.stability,
            }
        )
    return pd.DataFrame(new, columns=[*rows.columns, "silhouette", "stable_points", "stability"])


# below this silhouette a partition shows little structure (Kaufman & Rousseeuw's rule of
# thumb: 0.26-0.50 weak, 0.51-0.70 reasonable, above strong)
WEAK_SILHOUETTE = 0.25


def believe_table(all_rows: pd.DataFrame) -> pd.DataFrame:
    """What a user without labels gets, per data set and model, beside what the labels say:
    the pipeline's answer (AP at the default preference, the median), the label-free choice
    (``ap-silhouette``) with its confidence (silhouette, stable sweep points), the true K and
    the best algorithm at the true K (AP included) on the default features."""
    rows = []
    for (dataset, model), table in all_rows.groupby(["dataset", "model"], sort=False):
        paper = table[table["features"] == table["features"].iloc[0]].set_index("algorithm")
        at_k = paper[paper.index.str.endswith(AT_TRUE_K)]
        best = at_k["ari"].idxmax()
        chosen = paper.loc[ap_row("silhouette")] if ap_row("silhouette") in paper.index else None
        silhouette = None if chosen is None else chosen.get("silhouette")
        rows.append(
            {
                "dataset": dataset,
                "model": model,
                "median: K": int(paper.loc[AP_MEDIAN, "n_clusters"]),
                "median: ARI": paper.loc[AP_MEDIAN, "ari"],
                "silhouette: K": None if chosen is None else int(chosen["n_clusters"]),
                "silhouette": silhouette,
                "stable points": None if chosen is None else chosen.get("stable_points"),
                "resampled ARI": None if chosen is None else chosen.get("stability"),
                "structure": ""
                if silhouette is None or silhouette != silhouette
                else ("weak" if silhouette < WEAK_SILHOUETTE else "clear"),
                "silhouette: ARI": None if chosen is None else chosen["ari"],
                "true K": int(table["n_true_classes"].iloc[0]),
                "best at true K": best.removesuffix(AT_TRUE_K),
                "its ARI": at_k.loc[best, "ari"],
            }
        )
    return pd.DataFrame(rows)


@dataclass(frozen=True)
class ResultsSection:
    """One data set's part of the report: ``text`` its Markdown (images linked as
    ``results/<file>``), ``rows`` its experiment rows, ``restarts`` the restart counts,
    ``images`` file name -> PNG bytes. Empty ``text``: nothing to report (no labels)."""

    dataset: str
    text: str
    rows: pd.DataFrame = field(default_factory=pd.DataFrame)
    restarts: pd.DataFrame = field(default_factory=pd.DataFrame)
    images: dict[str, bytes] = field(default_factory=dict)


def write_report(docs: Path, sections: dict[str, ResultsSection], expected: list[str]) -> Path:
    """Write each section's files under ``docs/results/`` and ``docs/results.md`` joining the
    sections of the ``expected`` data sets (in that order); the expected ones without a
    section are named at the top. Under a lock per folder (two runs may finish at once)."""
    folder = docs / "results"
    present = [d for d in expected if d in sections and sections[d].text]
    key = hashlib.sha1(str(docs.resolve()).encode()).hexdigest()[:16]
    with exclusive(f"results-report-{key}"):  # one lock per report folder
        folder.mkdir(parents=True, exist_ok=True)
        for name in present:
            part = sections[name]
            for file_name, image in part.images.items():
                (folder / file_name).write_bytes(image)
            part.rows.to_csv(folder / f"{name}.csv", index=False)
            part.restarts.to_csv(folder / f"{name}_restarts.csv", index=False)
            (folder / f"{name}.md").write_text(part.text)
        frames = [sections[d].rows.assign(dataset=d) for d in present]
        all_rows = pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()
        lines = [
            "# Results",
            "",
            "Generated by the `results_report` asset from the last run of every data set "
            "(`make run`, or `make results` for the report alone); do not edit by hand. Every "
            "row is also an MLflow run (experiment `motion-prototypes`, tag "
            "`experiment=results`) but the `ap-silhouette` ones, read from the preference "
            "sweep's run (tag `algorithm=ap-sweep`). ARI, NMI and purity compare the clusters "
            "with the data set's labels; `seconds` include fitting the features.",
            "",
        ]
        missing = [d for d in expected if d not in present]
        if missing:
            lines += [
                f"Not in this report: {', '.join(missing)} (no labels, or no run of theirs "
                "has reached the `results` asset yet: see the Dagster run and its "
                "failed steps).",
                "",
            ]
        if len(all_rows):
            lines += _summary(all_rows)
        lines += [sections[d].text for d in present]
        target = docs / "results.md"
        partial = target.with_suffix(".md.partial")
        partial.write_text("\n".join(lines))
        os.replace(partial, target)  # readers never see a half-written report
    return target


def summary_table(all_rows: pd.DataFrame) -> pd.DataFrame:
    """One row per data set and model of the experiment rows ``all_rows`` (with a ``dataset``
    column): true K, the model's default preference and AP there (clusters, ARI), AP at the
    median (the paper's), AP at the true K and the best baseline there, on the default
    features. The minimum and every label-free preference: :func:`preference_table` and the
    data set's own section."""
    rows = []
    for (dataset, model), table in all_rows.groupby(["dataset", "model"], sort=False):
        paper = table[table["features"] == table["features"].iloc[0]].set_index("algorithm")
        baselines = paper[~paper.index.str.startswith(AP_PREFIX)]
        default = default_row(model)
        rows.append(
            {
                "dataset": dataset,
                "model": model,
                "true K": int(table["n_true_classes"].iloc[0]),
                "default": default.removeprefix(AP_PREFIX),
                "AP default: clusters": paper["n_clusters"].get(default),
                "AP default: ARI": paper["ari"].get(default),
                "AP median: clusters": int(paper.loc[AP_MEDIAN, "n_clusters"]),
                "AP median: ARI": paper.loc[AP_MEDIAN, "ari"],
                "AP at K: ARI": paper.loc[AP_AT_TRUE_K, "ari"],
                "best baseline at K": baselines["ari"].idxmax(),
                "its ARI": baselines["ari"].max(),
            }
        )
    return pd.DataFrame(rows)


def _summary(all_rows: pd.DataFrame) -> list[str]:
    headline_table, headline = headline_verdict(all_rows)
    lines = [
        "## Summary",
        "",
        "One row per data set and motion model, on each model's configured similarity (DMP: "
        f"the paper's weights, ridge {RIDGE:g}, the data set's n_basis; HMM: eq. (4) with the "
        "configured scaling; the other models: their settings' defaults). `default` is the "
        "model's label-free default preference (the library's, chosen by the rule under "
        '"Choosing the preference without labels"), and `AP default` AP there; AP at the '
        "other preferences is in that section and in each data set's.",
        "",
        summary_table(all_rows).round(3).to_markdown(index=False),
        "",
        "## Which answer to believe: the headline model",
        "",
        "The rule, stated before the models were measured: the headline model is the one with "
        "the highest mean over the data sets of the mean ARI of AP at the model's default "
        "preference and at the true K, among the models that are on no data set more than "
        f"{HEADLINE_MARGIN} below the paper's DMP weights there. The headline is a library "
        "default (`motion.settings.HEADLINE_MODEL`), decided by this rule on the seven shared "
        'data sets (section "Label-free criteria on the seven shared data sets"); this table '
        "applies it to the data sets of this report. Every run, of any data set, names it.",
        "",
        headline_table.round(3).to_markdown(index=False) if len(headline_table) else "(none)",
        "",
        *_headline_lines(headline),
        "",
        "## What to believe without labels",
        "",
        "What the pipeline answers on its own (AP at the model's default preference), the "
        "label-free choice of the number of groups (the sweep's highest silhouette) with how "
        "sure it is (the silhouette: below "
        f"{WEAK_SILHOUETTE} the data show little group structure, and no K should be trusted; "
        "the sweep points over which the same K holds, and the resampled ARI: AP at the same "
        f"preference on {defaults.RESAMPLING_TRIALS} random "
        f"{defaults.RESAMPLING_FRACTION * 100:g} % subsets of the segments against the full "
        "partition, 1 = "
        "the groups hold), beside what the labels say: the true "
        "K and the best algorithm there. The ARI columns need the labels; a user without "
        "them reads the K, silhouette and structure columns.",
        "",
        believe_table(all_rows)
        .assign(headline=lambda table: table["model"] == HEADLINE_MODEL)
        .round(3)
        .to_markdown(index=False),
        "",
        *_preference_lines(all_rows),
        *label_free_lines(),
        "## Experiment variants",
        "",
        "Per model with variants (DMP feature variants, HMM distance scalings): mean ARI of AP "
        "at the median preference and at the true K, minus the same for the model's "
        f"configured similarity (ties within {TIE}). A variant becomes a default only when it "
        "wins on more than one data set and loses on none.",
        "",
    ]
    for model in all_rows["model"].unique():
        verdict, recommended = variant_verdict(all_rows, model)
        if len(verdict):
            reference = all_rows[all_rows["model"] == model]["features"].iloc[0]
            lines += [f"### {model} (against `{reference}`)", "", verdict.to_markdown(index=False)]
            lines += [
                "",
                "Variants that qualify: "
                + (", ".join(f"`{v}`" for v in recommended) if recommended else "none")
                + ".",
                "",
            ]
    return lines


def _headline_lines(by_rule: str | None) -> list[str]:
    """The library's headline model, and what the rule says on the data sets of this report."""
    lines = [f"**Headline model: `{HEADLINE_MODEL}`** (the library's default)."]
    if by_rule is None:
        lines.append("On the data sets of this report no model qualifies by the rule.")
    elif by_rule != HEADLINE_MODEL:
        lines.append(
            f"On the data sets of this report the rule picks `{by_rule}` instead: the default "
            "is decided on the seven shared data sets, so a report of fewer can differ."
        )
    return [" ".join(lines)]


# benchmarks/label_free.py's table: every model x label-free criterion on the seven shared sets
LABEL_FREE_RESULTS = Path(__file__).resolve().parents[1] / "benchmarks/results/label_free.csv"


def label_free_lines(path: Path = LABEL_FREE_RESULTS) -> list[str]:
    """The section of issue 48's label-free rule, from the benchmark's stored table (which
    ``make run`` does not recompute: ``benchmarks/label_free.py`` does): every model x
    criterion x shared set as K / ARI, and both rules' tables."""
    if not path.exists():
        return []
    table = pd.read_csv(path)
    measured = table[table["model"] != "consensus partition"]
    cells = measured.assign(
        cell=[f"{k:.0f} / {a:.3f}" for k, a in zip(measured["K"], measured["ARI"], strict=True)]
    )
    wide = cells.pivot_table(
        index=["dataset", "model"], columns="criterion", values="cell", aggfunc="first", sort=False
    )[[c for c in CRITERIA if c in set(measured["criterion"])]]
    best = measured.groupby(["dataset", "model"], sort=False)[
        ["true K", "AP at K", "best at K"]
    ].first()
    verdict = label_free_rule(measured)
    headline = label_free_headline(measured, verdict)
    consensus = table[table["model"] == "consensus partition"][["dataset", "true K", "K", "ARI"]]
    return [
        "## Label-free criteria on the seven shared data sets",
        "",
        f"From `benchmarks/label_free.py` ({len(measured['dataset'].unique())} data sets: blocks, "
        "LASA, LASA multi, NATOPS, RacketSports, GunPoint and the PenDigits sample), every model "
        "(and, `<model>²`, the feature models with minus the squared distance) at every "
        "criterion of `motion/ap/label_free.py`, each cell K / ARI; `best at K` is the highest of "
        "AP and every baseline told the true K. The defaults are chosen here, by the rule stated "
        f"in issue 48 before it ran: per model the criterion with the smallest mean shortfall "
        f"(best at K - ARI), among those never more than {LABEL_FREE_LOSS} below the median.",
        "",
        best.join(wide).reset_index().round(3).to_markdown(index=False),
        "",
        "The rule, criterion by criterion (`chosen`: the model's default):",
        "",
        verdict.round(3).to_markdown(index=False),
        "",
        "The headline by issue 36's rule on these sets ((ARI at the default + AP at K) / 2, "
        f"never more than {HEADLINE_MARGIN} below dmp):",
        "",
        headline.round(3).to_markdown(index=False),
        "",
        "The consensus partition itself (evidence accumulation over every model's sweep "
        "partitions, cut at the longest lifetime; not one model's preference, so no default):",
        "",
        consensus.round(3).to_markdown(index=False),
        "",
    ]


def _preference_lines(all_rows: pd.DataFrame) -> list[str]:
    """The section comparing the label-free preference criteria with the median."""
    table = preference_table(all_rows)
    if table.empty:
        return []
    return [
        "## Choosing the preference without labels",
        "",
        "Three label-free preferences per model: the median of the similarities (the paper's), "
        "`silhouette` (AP at the preference sweep's partition with the highest silhouette on "
        "the similarity, 2 to n/2 clusters) and `merged` (AP at the median, its clusters "
        "merged exemplar by exemplar as R apcluster's aggExCluster, cut at the highest "
        "silhouette). No labels are used by any. Per data set and model, on the default "
        "features:",
        "",
        table.round(3).to_markdown(index=False),
        "",
        "Issue 36's rule on the data sets of this report (it chose the defaults until issue "
        "48): a criterion replaces the median as a model's default when it loses on none by "
        f"more than {PREFERENCE_LOSS} ARI and wins on at least one by at least "
        f"{PREFERENCE_WIN}. The library's defaults (`library default`: "
        "`motion.settings.MODEL_DEFAULTS`) are now chosen on seven shared data sets, by the "
        "rule of the next section:",
        "",
        preference_verdict_per_model(table).round(3).to_markdown(index=False),
        "",
    ]

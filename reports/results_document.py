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
from motion.ap.label_free import levels
from motion.ap.sweep import PreferenceSweep
from motion.models import MODEL_IDS
from motion.research.experiments import AP_AT_TRUE_K, AP_MEDIAN, AT_TRUE_K, ap_row
from reports.results_summary import _summary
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

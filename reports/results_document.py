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
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from motion.dmp import RIDGE
from motion.models import MODEL_IDS
from motion.sweep import PreferenceSweep
from resources.locks import exclusive

# The ARIs a feature variant is judged on, against the paper's features on the same data set.
VERDICT_ALGORITHMS = ("ap-median", "ap-true-k")
# The headline rule (docs/findings.md, "The motion models"): the model with the highest mean over
# the data sets of the mean ARI of VERDICT_ALGORITHMS on its configured similarity, among the
# models that are on no data set more than HEADLINE_MARGIN below the reference model there
# (the paper's DMP weights, first in the registry).
HEADLINE_REFERENCE = MODEL_IDS[0]
HEADLINE_MARGIN = 0.05
# An ARI difference smaller than this is a tie.
TIE = 0.005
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
) -> str:
    """The Markdown section of one data set. ``rows``: the experiment rows (model, features,
    algorithm, n_clusters, ari, ...); ``sweeps``/``subsets`` per model as the sweep and
    subset assets return them; ``images`` maps a caption to a file name beside the report;
    ``notes`` what a reader must know about the data set's run (e.g. fallback HMM fits)."""
    k = int(rows["n_true_classes"].iloc[0])
    lines = [f"## {dataset}", ""]
    if description:
        lines += [f"{description}.", ""]
    lines += [f"{int(rows['n_segments'].iloc[0])} segments, {k} true classes.", ""]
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
    if len(restarts):
        lines += [
            "### Restarts K-means and K-medoids need",
            "",
            "From a pool of single-start runs (different seeds) at the true K: `p_best` is the "
            "share of single runs that reach the lowest objective found, `restarts_for_target` "
            "the restarts after which 95 % of best-of-r runs would reach it, and `hit_rate_at_r`"
            " the share of 200 repeated best-of-r trials that did. With `hits` = 1 the best may"
            " not be the optimum and the count is a lower bound.",
            "",
            restarts.round(3).to_markdown(index=False),
            "",
        ]
    for caption, name in images.items():
        lines += [f"![{caption}](results/{name})", ""]
    return "\n".join(lines)


def _headline(paper: pd.DataFrame) -> list[str]:
    by_algorithm = paper.set_index("algorithm")
    ap_k = by_algorithm.loc["ap-true-k", "ari"]
    baselines = paper[
        paper["algorithm"].str.endswith("-true-k") & (paper["algorithm"] != "ap-true-k")
    ]
    best = baselines.loc[baselines["ari"].idxmax()]

    def marked(algorithm: str) -> str:
        """ " (note)" after a figure whose row carries a note, e.g. not converged."""
        note = by_algorithm["note"].get(algorithm) if "note" in by_algorithm else None
        return f" ({note})" if isinstance(note, str) and note else ""

    return [
        f"With the {paper['features'].iloc[0]} features: AP at the median preference "
        f"ARI {by_algorithm.loc['ap-median', 'ari']:.3f} "
        f"({int(by_algorithm.loc['ap-median', 'n_clusters'])} clusters{marked('ap-median')}); "
        f"AP at the true K ARI {ap_k:.3f}{marked('ap-true-k')}, best baseline at K "
        f"{best['algorithm']} {best['ari']:.3f} "
        f"(AP {'+' if ap_k >= best['ari'] else ''}{ap_k - best['ari']:.3f})."
    ]


def variant_verdict(all_rows: pd.DataFrame, model: str) -> tuple[pd.DataFrame, list[str]]:
    """Each experiment variant of ``model`` against its configured similarity (the model's
    first ``features``: the DMP's paper weights, the HMM's configured scaling), data set by
    data set.

    Returns a table (variant x data set: the mean ARI difference over
    :data:`VERDICT_ALGORITHMS`) and the variants that win (difference > :data:`TIE`) on more
    than one data set and lose on none: the ones that deserve to be defaults.
    """
    mine = all_rows[(all_rows["model"] == model) & all_rows["algorithm"].isin(VERDICT_ALGORITHMS)]
    if mine.empty:
        return pd.DataFrame(), []
    reference = mine["features"].iloc[0]
    mean_ari = mine.groupby(["dataset", "features"])["ari"].mean().unstack("dataset")
    if reference not in mean_ari.index or len(mean_ari) < 2:
        return pd.DataFrame(), []
    difference = mean_ari.drop(index=reference) - mean_ari.loc[reference]
    wins = (difference > TIE).sum(axis=1)
    losses = (difference < -TIE).sum(axis=1)
    table = difference.round(3)
    table["wins"], table["losses"] = wins, losses
    recommended = [v for v in table.index if wins[v] > 1 and losses[v] == 0]
    return table.reset_index(), recommended


def model_scores(all_rows: pd.DataFrame) -> pd.DataFrame:
    """Model x data set: the mean ARI of :data:`VERDICT_ALGORITHMS` on each model's configured
    similarity (its first ``features``)."""
    first = all_rows.groupby("model", sort=False)["features"].transform("first")
    configured = all_rows[(all_rows["features"] == first)]
    chosen = configured[configured["algorithm"].isin(VERDICT_ALGORITHMS)]
    table = chosen.groupby(["model", "dataset"], sort=False)["ari"].mean().unstack("dataset")
    return table.reindex([m for m in MODEL_IDS if m in table.index])


def headline_verdict(all_rows: pd.DataFrame) -> tuple[pd.DataFrame, str | None]:
    """The headline rule applied to the experiment rows of every data set: a table (model x
    data set scores, their mean, the worst difference to the reference model, whether the
    model qualifies) and the headline model (None when no model has every data set's rows)."""
    scores = model_scores(all_rows)
    if scores.empty or HEADLINE_REFERENCE not in scores.index:
        return pd.DataFrame(), None
    complete = scores.dropna()
    table = scores.copy()
    table["mean"] = scores.mean(axis=1)
    table["worst vs reference"] = (scores - scores.loc[HEADLINE_REFERENCE]).min(axis=1)
    table["qualifies"] = table.index.isin(complete.index) & (
        table["worst vs reference"] >= -HEADLINE_MARGIN
    )
    qualified = table[table["qualifies"]]
    headline = str(qualified["mean"].idxmax()) if len(qualified) else None
    table["headline"] = [model == headline for model in table.index]
    return table.reset_index(), headline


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
                "algorithm": "ap-silhouette",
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
        at_k = paper[paper.index.str.endswith("-true-k")]
        best = at_k["ari"].idxmax()
        chosen = paper.loc["ap-silhouette"] if "ap-silhouette" in paper.index else None
        silhouette = None if chosen is None else chosen.get("silhouette")
        rows.append(
            {
                "dataset": dataset,
                "model": model,
                "median: K": int(paper.loc["ap-median", "n_clusters"]),
                "median: ARI": paper.loc["ap-median", "ari"],
                "silhouette: K": None if chosen is None else int(chosen["n_clusters"]),
                "silhouette": silhouette,
                "stable points": None if chosen is None else chosen.get("stable_points"),
                "resampled ARI": None if chosen is None else chosen.get("stability"),
                "structure": ""
                if silhouette is None or silhouette != silhouette
                else ("weak" if silhouette < WEAK_SILHOUETTE else "clear"),
                "silhouette: ARI": None if chosen is None else chosen["ari"],
                "true K": int(table["n_true_classes"].iloc[0]),
                "best at true K": best.removesuffix("-true-k"),
                "its ARI": at_k.loc[best, "ari"],
            }
        )
    return pd.DataFrame(rows)


def preference_verdict(all_rows: pd.DataFrame) -> tuple[pd.DataFrame, dict]:
    """The label-free preference (``ap-silhouette``) against the median (``ap-median``), the
    default, on the default features: the ARI difference per data set and model, and per
    data set the mean over models. Returns the table and {"wins", "losses"} counted over data
    sets (difference beyond :data:`TIE`), the rule a default must pass."""
    paper = all_rows[
        all_rows["features"] == all_rows.groupby("model")["features"].transform("first")
    ]
    chosen = paper[paper["algorithm"].isin(["ap-median", "ap-silhouette"])]
    ari = chosen.pivot_table(index=["dataset", "model"], columns="algorithm", values="ari")
    if "ap-silhouette" not in ari:
        return pd.DataFrame(), {"wins": 0, "losses": 0}
    k = chosen.pivot_table(index=["dataset", "model"], columns="algorithm", values="n_clusters")
    table = pd.DataFrame(
        {
            "true K": paper.groupby(["dataset", "model"])["n_true_classes"].first(),
            "median: K": k["ap-median"],
            "median: ARI": ari["ap-median"],
            "silhouette: K": k["ap-silhouette"],
            "silhouette: ARI": ari["ap-silhouette"],
            "difference": ari["ap-silhouette"] - ari["ap-median"],
        }
    ).dropna(subset=["difference"])
    per_dataset = table.groupby(level="dataset", sort=False)["difference"].mean()
    counts = {"wins": int((per_dataset > TIE).sum()), "losses": int((per_dataset < -TIE).sum())}
    return table.reset_index(), counts


def preference_verdict_per_model(table: pd.DataFrame) -> pd.DataFrame:
    """The same rule model by model: per model (rows of :func:`preference_verdict`'s table)
    the data sets where the label-free preference wins and loses against the median."""
    grouped = table.groupby("model", sort=False)["difference"]
    verdict = pd.DataFrame(
        {"wins": grouped.apply(lambda d: int((d > TIE).sum())),
         "losses": grouped.apply(lambda d: int((d < -TIE).sum()))}
    )  # fmt: skip
    verdict["qualifies"] = (verdict["wins"] > 1) & (verdict["losses"] == 0)
    return verdict.reset_index()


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
    column): true K, AP at the median, minimum and silhouette preference (clusters, ARI), AP
    at the true K and the best baseline there, on the default features."""
    rows = []
    for (dataset, model), table in all_rows.groupby(["dataset", "model"], sort=False):
        paper = table[table["features"] == table["features"].iloc[0]].set_index("algorithm")
        baselines = paper.drop(
            index=["ap-median", "ap-min", "ap-true-k", "ap-silhouette"], errors="ignore"
        )
        silhouette = paper["n_clusters"].get("ap-silhouette"), paper["ari"].get("ap-silhouette")
        rows.append(
            {
                "dataset": dataset,
                "model": model,
                "true K": int(table["n_true_classes"].iloc[0]),
                "AP median: clusters": int(paper.loc["ap-median", "n_clusters"]),
                "AP median: ARI": paper.loc["ap-median", "ari"],
                "AP min: clusters": int(paper.loc["ap-min", "n_clusters"]),
                "AP min: ARI": paper.loc["ap-min", "ari"],
                "AP silhouette: clusters": silhouette[0],
                "AP silhouette: ARI": silhouette[1],
                "AP at K: ARI": paper.loc["ap-true-k", "ari"],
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
        "configured scaling; trajectory, dtw, fused: their settings' defaults).",
        "",
        summary_table(all_rows).round(3).to_markdown(index=False),
        "",
        "## Which answer to believe: the headline model",
        "",
        "The rule, stated before the models were measured (docs/findings.md): the headline "
        "model is the one with the highest mean over the data sets of the mean ARI of AP at "
        "the median preference and at the true K, among the models that are on no data set more "
        "than "
        f"{HEADLINE_MARGIN} below the paper's DMP weights there.",
        "",
        headline_table.round(3).to_markdown(index=False) if len(headline_table) else "(none)",
        "",
        f"**Headline model: `{headline}`.**" if headline else "No model qualifies.",
        "",
        "## What to believe without labels",
        "",
        "What the pipeline answers on its own (AP at the median preference, the default), the "
        "label-free choice of the number of groups (the sweep's highest silhouette) with how "
        "sure it is (the silhouette: below "
        f"{WEAK_SILHOUETTE} the data show little group structure, and no K should be trusted; "
        "the sweep points over which the same K holds, and the resampled ARI: AP at the same "
        "preference on 10 random 80 % subsets of the segments against the full partition, 1 = "
        "the groups hold), beside what the labels say: the true "
        "K and the best algorithm there. The ARI columns need the labels; a user without "
        "them reads the K, silhouette and structure columns.",
        "",
        believe_table(all_rows)
        .assign(headline=lambda table: table["model"] == headline)
        .round(3)
        .to_markdown(index=False),
        "",
        *_preference_lines(all_rows),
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


def _preference_lines(all_rows: pd.DataFrame) -> list[str]:
    """The section comparing the label-free preference with the median (the default)."""
    table, counts = preference_verdict(all_rows)
    if table.empty:
        return []
    qualifies = counts["wins"] > 1 and counts["losses"] == 0
    return [
        "## Choosing the preference without labels",
        "",
        "`preference: silhouette` runs AP at the preference sweep's partition with the highest "
        "silhouette on the similarity (2 to n/2 clusters; no labels used). Against the median "
        f"(the default), per data set and model, on the default features (ties within {TIE}):",
        "",
        table.round(3).to_markdown(index=False),
        "",
        f"Over data sets (the mean over the models): wins {counts['wins']}, losses "
        f"{counts['losses']}; it "
        + ("qualifies" if qualifies else "does not qualify")
        + " as the default by the rule (wins on more than one data set, loses on none). Model "
        "by model, by the same rule:",
        "",
        preference_verdict_per_model(table).to_markdown(index=False),
        "",
    ]

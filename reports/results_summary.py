"""The results report's summary (docs/results.md's ``## Summary``, which the README repeats):
the table of every data set's rows, what to believe of each answer, the headline rule's lines,
the preference modes and the label-free rule's measured lines."""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from motion import settings as defaults
from motion.ap.label_free import CRITERIA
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

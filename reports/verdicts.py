"""The report's verdict rules, computed from the experiment rows of every data set (so that no
verdict in docs/results.md is typed by hand): which feature variants deserve to be defaults,
which label-free preference each model takes, and which model is the headline.

Each rule was stated before the models were measured (docs/results.md says where); the
constants it uses are in :mod:`motion.settings` (HEADLINE_MARGIN, PREFERENCE_LOSS,
PREFERENCE_WIN).
"""

from __future__ import annotations

import pandas as pd

from motion.ap.label_free import CRITERIA
from motion.models import MODEL_IDS
from motion.research.experiments import AP_AT_TRUE_K, AP_MEDIAN, ap_row
from motion.settings import HEADLINE_MARGIN, PREFERENCE_LOSS, PREFERENCE_WIN, APSettings

# The ARIs a feature variant is judged on, against the paper's features on the same data set.
VERDICT_ALGORITHMS = (AP_MEDIAN, AP_AT_TRUE_K)
# The headline rule (motion.settings.HEADLINE_MODEL): the model with the highest mean over the
# data sets of the mean ARI of AP at the model's default preference and at the true K on its
# configured similarity, among the models that are on no data set more than HEADLINE_MARGIN
# below the reference model there (the paper's DMP weights, first in the registry).
HEADLINE_REFERENCE = MODEL_IDS[0]
# The label-free preference criteria beside the median, each an experiment row "ap-<mode>"
LABEL_FREE_MODES = ("silhouette", "merged")
# An ARI difference smaller than this is a tie.
TIE = 0.005
# Issue 48's rule (benchmarks/label_free.py): a label-free criterion may be a model's default
# only when it is on no shared data set more than this below the median.
LABEL_FREE_LOSS = 0.05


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


def default_row(model: str) -> str:
    """The experiment row of AP at ``model``'s library default preference, e.g. 'ap-median'."""
    preference = APSettings.resolve({}, model).preference
    return ap_row(preference) if isinstance(preference, str) else AP_MEDIAN


def model_scores(all_rows: pd.DataFrame) -> pd.DataFrame:
    """Model x data set: the mean ARI of AP at the model's default preference
    (:func:`default_row`) and at the true K, on each model's configured similarity (its first
    ``features``)."""
    first = all_rows.groupby("model", sort=False)["features"].transform("first")
    configured = all_rows[(all_rows["features"] == first)]
    wanted = configured["algorithm"] == configured["model"].map(default_row)
    chosen = configured[wanted | (configured["algorithm"] == AP_AT_TRUE_K)]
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


def preference_table(all_rows: pd.DataFrame) -> pd.DataFrame:
    """Per data set and model, on the default features: the true K, then K and ARI of AP at
    the median and at each label-free criterion of :data:`LABEL_FREE_MODES` (the rows
    ``ap-<mode>``), and each criterion's ARI minus the median's."""
    paper = all_rows[
        all_rows["features"] == all_rows.groupby("model")["features"].transform("first")
    ]
    names = [AP_MEDIAN, *(ap_row(mode) for mode in LABEL_FREE_MODES)]
    chosen = paper[paper["algorithm"].isin(names)]
    ari = chosen.pivot_table(index=["dataset", "model"], columns="algorithm", values="ari")
    k = chosen.pivot_table(index=["dataset", "model"], columns="algorithm", values="n_clusters")
    if AP_MEDIAN not in ari:
        return pd.DataFrame()
    table = pd.DataFrame(
        {"true K": paper.groupby(["dataset", "model"])["n_true_classes"].first()}
    ).reindex(ari.index)
    for mode in ("median", *LABEL_FREE_MODES):
        if ap_row(mode) in ari:
            table[f"{mode}: K"] = k[ap_row(mode)]
            table[f"{mode}: ARI"] = ari[ap_row(mode)]
    for mode in LABEL_FREE_MODES:
        if ap_row(mode) in ari:
            table[f"{mode} - median"] = ari[ap_row(mode)] - ari[AP_MEDIAN]
    return table.reset_index()


def preference_verdict_per_model(table: pd.DataFrame) -> pd.DataFrame:
    """The rule of :data:`motion.settings.MODEL_DEFAULTS`, model by model and criterion by
    criterion (rows of :func:`preference_table`): the worst and the best difference against
    the median over the data sets, whether the criterion qualifies (loses on none by more
    than PREFERENCE_LOSS, wins on one at least by PREFERENCE_WIN), and the library's default
    preference of the model."""
    rows = []
    for model, mine in table.groupby("model", sort=False):
        for mode in LABEL_FREE_MODES:
            column = f"{mode} - median"
            if column not in mine or mine[column].isna().all():
                continue
            difference = mine[column]
            rows.append(
                {
                    "model": model,
                    "criterion": mode,
                    "data sets": int(difference.notna().sum()),
                    "worst": difference.min(),
                    "best": difference.max(),
                    "qualifies": bool(
                        difference.min() >= -PREFERENCE_LOSS - 1e-12
                        and difference.max() >= PREFERENCE_WIN
                    ),
                    "library default": str(APSettings.resolve({}, model).preference),
                }
            )
    return pd.DataFrame(rows)


def label_free_rule(table: pd.DataFrame) -> pd.DataFrame:
    """Issue 48's rule 1 on ``table`` (benchmarks/label_free.py's rows: dataset, model,
    criterion, ARI, best at K, ...): per model and criterion the mean shortfall against the best
    ARI at the true K, the worst difference to the median, whether it qualifies (never more
    than LABEL_FREE_LOSS below the median) and which is chosen (the qualifying one with the
    smallest mean shortfall)."""
    rows = []
    models = [m for m in table["model"].unique() if m != "consensus partition"]
    for model in models:
        mine = table[table["model"] == model]
        ari = mine.pivot_table(index="dataset", columns="criterion", values="ARI")
        best = mine.groupby("dataset")["best at K"].first()
        for criterion in CRITERIA:
            against = ari[criterion] - ari["median"]
            rows.append(
                {
                    "model": model,
                    "criterion": criterion,
                    "sets": int(ari[criterion].notna().sum()),
                    "mean ARI": ari[criterion].mean(),
                    "mean shortfall": (best - ari[criterion]).mean(),
                    "worst vs median": against.min(),
                    "worst set": against.idxmin(),
                    "qualifies": bool(against.min() >= -LABEL_FREE_LOSS - 1e-12),
                }
            )
    verdict = pd.DataFrame(rows)
    verdict["chosen"] = False
    for _, mine in verdict.groupby("model", sort=False):
        qualified = mine[mine["qualifies"]]
        verdict.loc[qualified["mean shortfall"].idxmin(), "chosen"] = True
    return verdict


def label_free_headline(table: pd.DataFrame, verdict: pd.DataFrame) -> pd.DataFrame:
    """Issue 48's rule 2 (issue 36's headline rule on the seven sets) over the configured
    models (not the squared forms): per model and set (ARI at its chosen default + AP at the
    true K) / 2, their mean, the worst difference to dmp, whether it qualifies, the headline."""
    chosen = verdict[verdict["chosen"]].set_index("model")["criterion"]
    score = {}
    for model in MODEL_IDS:
        mine = table[(table["model"] == model) & (table["criterion"] == chosen[model])]
        score[model] = ((mine["ARI"] + mine["AP at K"]) / 2).set_axis(mine["dataset"])
    scores_table = pd.DataFrame(score).T
    result = scores_table.copy()
    result["default"] = chosen.reindex(result.index)
    result["mean"] = scores_table.mean(axis=1)
    result["worst vs dmp"] = (scores_table - scores_table.loc["dmp"]).min(axis=1)
    result["qualifies"] = result["worst vs dmp"] >= -HEADLINE_MARGIN - 1e-12
    qualified = result[result["qualifies"]]
    result["headline"] = result.index == qualified["mean"].idxmax()
    return result.reset_index(names="model")

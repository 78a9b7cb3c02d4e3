"""docs/results.md: sections joined from the data sets present, and the variant verdict."""

import pandas as pd
import pytest

from reports.results_document import (
    ResultsSection,
    restarts_paragraph,
    write_report,
)
from reports.verdicts import variant_verdict
from tests.conftest import mlflow_store


def _rows(dataset, aris, model="dmp"):
    """Experiment rows of one data set: {features: ari} at ap-median and ap-true-k."""
    rows = []
    for features, ari in aris.items():
        for algorithm in ("ap-median", "ap-true-k", "ap-min", "kmeans-true-k"):
            rows.append(
                {
                    "dataset": dataset,
                    "model": model,
                    "features": features,
                    "algorithm": algorithm,
                    "ari": ari,
                    "n_clusters": 3,
                }
            )
    return rows


def test_a_variant_qualifies_only_when_it_wins_twice_and_never_loses():
    rows = pd.DataFrame(
        _rows("a", {"paper": 0.5, "good": 0.7, "mixed": 0.9, "tie": 0.502})
        + _rows("b", {"paper": 0.5, "good": 0.6, "mixed": 0.8, "tie": 0.5})
        + _rows("c", {"paper": 0.5, "good": 0.5, "mixed": 0.1, "tie": 0.499})
    )
    table, recommended = variant_verdict(rows, "dmp")
    assert recommended == ["good"]
    by_variant = table.set_index("features")
    assert by_variant.loc["good", "wins"] == 2 and by_variant.loc["good", "losses"] == 0
    assert by_variant.loc["mixed", "losses"] == 1
    assert by_variant.loc["tie", "wins"] == 0  # within the tie margin


def _section(name):
    rows = pd.DataFrame(_rows(name, {"paper": 0.5})).drop(columns="dataset")
    rows["n_true_classes"] = 3
    return ResultsSection(name, f"## {name}\n", rows, rows.iloc[:0], {f"{name}.png": b"png"})


def test_report_joins_the_sections_of_the_data_sets_present(tmp_path):
    sections = {name: _section(name) for name in ("one", "two", "gone")}
    report = write_report(tmp_path, sections, ["one", "two"]).read_text()
    assert "## one" in report and "## two" in report and "## gone" not in report
    assert "## Summary" in report
    assert not list(tmp_path.glob("*.partial"))
    folder = tmp_path / "results"
    assert (folder / "one.png").read_bytes() == b"png" and (folder / "two.md").exists()
    assert pd.read_csv(folder / "one.csv")["ari"].tolist() == [0.5] * 4
    assert not (folder / "gone.md").exists()  # only the expected data sets are written


def test_report_says_which_data_sets_it_leaves_out(tmp_path):
    sections = {"one": _section("one"), "nolabels": ResultsSection("nolabels", "")}
    report = write_report(tmp_path, sections, ["one", "broken", "nolabels"]).read_text()
    assert "Not in this report: broken, nolabels (no labels, or no run" in report
    assert "Not in this report" not in write_report(tmp_path, sections, ["one"]).read_text()


def test_what_to_believe_puts_the_label_free_answer_beside_the_true_k():
    from reports.results_summary import _summary, believe_table
    from reports.verdicts import preference_table

    rows = pd.DataFrame(_rows("a", {"paper": 0.5}) + _rows("b", {"paper": 0.4}))
    rows["n_true_classes"] = 3
    rows.loc[(rows["dataset"] == "a") & (rows["algorithm"] == "kmeans-true-k"), "ari"] = 0.9
    label_free = pd.DataFrame(
        [
            {"dataset": "a", "model": "dmp", "features": "paper", "algorithm": "ap-silhouette",
             "ari": 0.8, "n_clusters": 3, "n_true_classes": 3, "silhouette": 0.6,
             "stable_points": 9},
            {"dataset": "b", "model": "dmp", "features": "paper", "algorithm": "ap-silhouette",
             "ari": 0.1, "n_clusters": 7, "n_true_classes": 3, "silhouette": 0.1,
             "stable_points": 1},
        ]
    )  # fmt: skip
    all_rows = pd.concat([rows, label_free], ignore_index=True)
    table = believe_table(all_rows).set_index("dataset")
    assert table.loc["a", "silhouette: K"] == 3 and table.loc["a", "structure"] == "clear"
    assert table.loc["b", "structure"] == "weak" and table.loc["b", "stable points"] == 1
    assert table.loc["a", "best at true K"] == "kmeans" and table.loc["a", "its ARI"] == 0.9
    assert table.loc["b", "best at true K"] == "ap"  # AP counts among the algorithms at K
    verdict = preference_table(all_rows).set_index("dataset")
    assert verdict["silhouette - median"].round(3).to_dict() == {"a": 0.3, "b": -0.3}
    assert "## What to believe without labels" in "\n".join(_summary(all_rows))


def test_a_label_free_preference_qualifies_when_it_loses_nowhere_and_wins_somewhere():
    """The rule of motion.settings.MODEL_DEFAULTS: a criterion qualifies for a model when it
    loses on no data set by more than PREFERENCE_LOSS and wins on one by PREFERENCE_WIN."""
    from motion.settings import PREFERENCE_LOSS, PREFERENCE_WIN
    from reports.verdicts import preference_table, preference_verdict_per_model

    median = {"a": 0.5, "b": 0.5, "c": 0.5}
    criteria = {
        "silhouette": {"a": 0.5 + PREFERENCE_WIN, "b": 0.5 - PREFERENCE_LOSS, "c": 0.5},
        "merged": {"a": 0.9, "b": 0.5 - PREFERENCE_LOSS - 0.002, "c": 0.5},  # one loss too many
    }
    rows = []
    for dataset, ari in median.items():
        for algorithm, value in [("ap-median", ari)] + [
            (f"ap-{mode}", by_dataset[dataset]) for mode, by_dataset in criteria.items()
        ]:
            rows.append({"dataset": dataset, "model": "dmp", "features": "paper",
                         "algorithm": algorithm, "ari": value, "n_clusters": 3,
                         "n_true_classes": 3})  # fmt: skip
    verdict = preference_verdict_per_model(preference_table(pd.DataFrame(rows)))
    verdict = verdict.set_index("criterion")
    assert bool(verdict.loc["silhouette", "qualifies"]) is True
    assert bool(verdict.loc["merged", "qualifies"]) is False
    assert verdict.loc["merged", "worst"] == pytest.approx(-PREFERENCE_LOSS - 0.002)


def test_issue_48s_rule_takes_the_smallest_shortfall_among_criteria_that_never_lose_much():
    """Per model: the criterion with the smallest mean shortfall against the best ARI at the
    true K, among those never more than LABEL_FREE_LOSS below the median on any set; then the
    headline among the models never more than HEADLINE_MARGIN below dmp."""
    from motion.ap.label_free import CRITERIA
    from reports.verdicts import LABEL_FREE_LOSS, label_free_headline, label_free_rule

    def rows_of(model, by_criterion, best=1.0, at_k=0.8):
        found = []
        for criterion in CRITERIA:
            for dataset, ari in by_criterion.get(criterion, by_criterion["median"]).items():
                found.append({"dataset": dataset, "model": model, "criterion": criterion,
                              "ARI": ari, "best at K": best, "AP at K": at_k})  # fmt: skip
        return found

    median = {"a": 0.5, "b": 0.5}
    table = pd.DataFrame(
        rows_of("dmp", {"median": median})
        + rows_of(
            "rocket",
            {
                "median": median,
                "silhouette": {"a": 0.9, "b": 0.5 - LABEL_FREE_LOSS - 0.01},  # best mean, a loss
                "gap": {"a": 0.7, "b": 0.5 - LABEL_FREE_LOSS + 0.01},
            },
        )
        + [
            row
            for model in ("hmm", "trajectory", "dtw", "fused")
            for row in rows_of(model, {"median": {"a": 0.1, "b": 0.1}})
        ]  # fmt: skip
    )
    verdict = label_free_rule(table).set_index(["model", "criterion"])
    assert not verdict.loc[("rocket", "silhouette"), "qualifies"]
    assert verdict.loc[("rocket", "gap"), "chosen"]
    assert verdict.loc[("rocket", "gap"), "mean shortfall"] == pytest.approx(1 - (0.7 + 0.46) / 2)
    assert verdict.loc[("dmp", "median"), "chosen"]
    headline = label_free_headline(table, verdict.reset_index()).set_index("model")
    assert headline.loc["rocket", "default"] == "gap" and headline.loc["rocket", "headline"]
    assert not headline.loc["hmm", "qualifies"]  # 0.45 - 0.65 below dmp


def test_the_headline_model_is_the_best_mean_that_never_falls_far_below_the_reference():
    """The README's rule: highest mean of AP's ARI (median, true K) over the data sets, among
    the models no more than HEADLINE_MARGIN below the reference model (the registry's first)
    on any data set; a model without rows on every data set does not qualify."""
    from motion.models import MODEL_IDS
    from motion.settings import HEADLINE_MARGIN
    from reports.verdicts import headline_verdict

    reference, good, risky, partial = MODEL_IDS[:4]
    scores = {  # model -> per data set ARI (the same at the median and at K here)
        reference: {"a": 0.5, "b": 0.9, "c": 0.3},
        good: {"a": 0.7, "b": 0.9 - HEADLINE_MARGIN + 0.01, "c": 0.5},
        risky: {"a": 1.0, "b": 0.9 - HEADLINE_MARGIN - 0.01, "c": 1.0},  # best mean, one loss
        partial: {"a": 1.0, "b": 1.0},  # missing data set c
    }
    rows = pd.DataFrame(
        [
            row
            for model, by_dataset in scores.items()
            for dataset, ari in by_dataset.items()
            for row in _rows(dataset, {f"{model} features": ari}, model=model)
        ]
    )
    table, headline = headline_verdict(rows)
    table = table.set_index("model")
    assert headline == good
    assert bool(table.loc[risky, "qualifies"]) is False and table.loc[risky, "mean"] > 0.8
    assert bool(table.loc[partial, "qualifies"]) is False
    assert table.loc[good, "worst vs reference"] == pytest.approx(-HEADLINE_MARGIN + 0.01)
    assert table["headline"].sum() == 1


def test_separate_runs_of_two_data_sets_each_write_a_report_of_every_data_set_done(
    tmp_path, monkeypatch, blocks_path
):
    """Two data sets run as separate commands (one Dagster home, one store), each ending with
    results_report: the second report holds both; and a report written while the other data
    set's run has not reached its section yet names what it has, then the next one holds both.
    (The real results_report asset, on stand-in results sections.)"""
    import shutil

    import dagster as dg

    from assets_defs.partitions import datasets
    from assets_defs.results import results_report
    from resources.mlflow_tracking import MLflowTracking
    from resources.stored_values import StoredValues

    for name in ("one", "two"):
        shutil.copytree(blocks_path, tmp_path / "data" / name)
    monkeypatch.setenv("MOTION_DATA_DIR", str(tmp_path / "data"))
    monkeypatch.setenv("MOTION_DOCS_DIR", str(tmp_path / "docs"))

    @dg.asset(name="results", partitions_def=datasets)
    def stand_in_results(context: dg.AssetExecutionContext) -> ResultsSection:
        return _section(context.partition_key)

    instance = dg.DagsterInstance.ephemeral()
    instance.add_dynamic_partitions("datasets", ["one", "two"])
    resources = {
        "mlflow": MLflowTracking(tracking_uri=mlflow_store(tmp_path)),
        "io_manager": StoredValues(base_dir=str(tmp_path / "storage")),
    }

    def run(name, selection):
        result = dg.materialize(
            [stand_in_results, results_report],
            selection=selection,
            partition_key=name,
            instance=instance,
            resources=resources,
        )
        assert result.success
        return (tmp_path / "docs" / "results.md").read_text()

    first = run("one", None)
    assert "## one" in first and "## two" not in first
    second = run("two", None)
    assert "## one" in second and "## two" in second
    # the other order of finishing: two's section stored, one's report written after it
    run("two", ["results"])
    assert "## two" in run("one", None)


def test_the_report_words_follow_the_defaults(tmp_path, monkeypatch):
    """Report prose is filled from the settings source (issue 38): changing a default there
    changes the sentence that names it."""
    from motion import settings

    sections = {"one": _section("one")}
    before = write_report(tmp_path, sections, ["one"]).read_text()
    assert "preference on 10 random 80 % subsets" in before
    monkeypatch.setattr(settings, "RESAMPLING_TRIALS", 7)
    monkeypatch.setattr(settings, "RESAMPLING_FRACTION", 0.6)
    after = write_report(tmp_path, sections, ["one"]).read_text()
    assert "preference on 7 random 60 % subsets" in after and "10 random 80 %" not in after
    monkeypatch.setattr(settings, "RESTART_TRIALS", 50)
    assert "the share of 50 repeated best-of-r trials" in restarts_paragraph()

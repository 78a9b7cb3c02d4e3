"""docs/results.md: sections joined from the data sets present, and the variant verdict."""

import pandas as pd

from pipelines.results_report import rebuild_report, variant_verdict


def _rows(dataset, aris):
    """Experiment rows of one data set: {features: ari} at ap-median and ap-true-k."""
    rows = []
    for features, ari in aris.items():
        for algorithm in ("ap-median", "ap-true-k", "ap-min", "kmeans-true-k"):
            rows.append(
                {
                    "dataset": dataset,
                    "model": "dmp",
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
    table, recommended = variant_verdict(rows)
    assert recommended == ["good"]
    by_variant = table.set_index("features")
    assert by_variant.loc["good", "wins"] == 2 and by_variant.loc["good", "losses"] == 0
    assert by_variant.loc["mixed", "losses"] == 1
    assert by_variant.loc["tie", "wins"] == 0  # within the tie margin


def test_report_joins_the_sections_of_the_data_sets_present(tmp_path):
    folder = tmp_path / "results"
    folder.mkdir()
    for name in ("one", "two", "gone"):
        (folder / f"{name}.md").write_text(f"## {name}\n")
        frame = pd.DataFrame(_rows(name, {"paper": 0.5})).drop(columns="dataset")
        frame["n_true_classes"] = 3
        frame.to_csv(folder / f"{name}.csv", index=False)
    report = rebuild_report(tmp_path, ["one", "two"]).read_text()
    assert "## one" in report and "## two" in report and "## gone" not in report
    assert "## Summary" in report
    assert not list(tmp_path.glob("*.partial"))


def test_report_says_which_data_sets_it_leaves_out(tmp_path):
    folder = tmp_path / "results"
    folder.mkdir()
    (folder / "one.md").write_text("## one\n")
    frame = pd.DataFrame(_rows("one", {"paper": 0.5})).drop(columns="dataset")
    frame["n_true_classes"] = 3
    frame.to_csv(folder / "one.csv", index=False)
    report = rebuild_report(tmp_path, ["one", "broken"]).read_text()
    assert "Not in this report: broken (no labels, or no run" in report
    assert "Not in this report" not in rebuild_report(tmp_path, ["one"]).read_text()

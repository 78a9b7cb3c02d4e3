"""Scores and the paper's Table I."""

import numpy as np
import pandas as pd
import pytest
from hypothesis import given
from hypothesis import strategies as st

from motion.data.metrics import (
    compare_partitions,
    confusion_table,
    purity,
    relabel,
    same_exemplars,
    scores,
)


def test_confusion_table_is_column_normalised_and_named_by_exemplar():
    truth = np.array(["A", "A", "A", "B", "B", "C"])
    found = np.array([0, 0, 1, 1, 1, 1])
    table = confusion_table(found, truth, exemplars=[0, 3], ids=list("uvwxyz"))
    assert table.index.tolist() == ["0: A (u)", "1: B (x)"]
    assert table.columns.tolist() == ["A", "B", "C"]
    assert np.allclose(table.sum(axis=0), 1.0)
    assert table.loc["0: A (u)", "A"] == pytest.approx(2 / 3)
    majority = confusion_table(found, truth)
    assert majority.index.tolist() == ["0: A (majority)", "1: B (majority)"]


def test_purity_by_hand():
    truth = ["A", "A", "A", "B", "B", "C"]
    found = [0, 0, 1, 1, 1, 1]
    assert purity(found, truth) == pytest.approx((2 + 2) / 6)


@given(st.lists(st.integers(0, 4), min_size=2, max_size=30))
def test_scores_do_not_depend_on_cluster_names(labels):
    labels = np.array(labels)
    renamed = (labels * 7 + 3) % 11  # an injective renaming
    assert scores(renamed, labels) == pytest.approx({"ari": 1.0, "nmi": 1.0, "purity": 1.0})
    assert np.array_equal(relabel(renamed), relabel(labels))


def test_same_exemplars():
    assert same_exemplars([3, 1], np.array([1, 3]))
    assert not same_exemplars([3, 1], [1, 4])


@given(st.lists(st.integers(0, 4), min_size=2, max_size=30), st.permutations(range(5)))
def test_a_relabelled_partition_compares_as_identical(labels, names):
    labels = np.array(labels)
    renamed = np.array(names)[labels]
    ids = [f"s{i}" for i in range(len(labels))]
    exemplars = np.array([np.flatnonzero(labels == k)[0] for k in np.unique(labels)])
    same = compare_partitions(ids, labels, exemplars, renamed, exemplars)
    assert same.ari == pytest.approx(1.0)
    assert same.grouped_differently == []
    assert same.exemplars_in_common == sorted(ids[i] for i in exemplars)
    assert same.contingency.to_numpy().sum() == len(labels)
    assert (same.contingency.to_numpy() > 0).sum() == len(np.unique(labels))  # a bijection


def test_a_moved_segment_is_grouped_differently():
    a = np.array([0, 0, 0, 1, 1, 1])
    b = np.array([0, 0, 1, 1, 1, 1])  # the third segment moved to the other cluster
    comparison = compare_partitions(list("uvwxyz"), a, [0, 3], b, [0, 4])
    assert comparison.grouped_differently == ["w"]
    assert comparison.exemplars_in_common == ["u"]
    assert comparison.contingency.loc[0, 1] == 1


def test_a_confusion_heatmap_writes_its_values_up_to_a_number_of_clusters():
    """Up to CONFUSION_VALUES_UP_TO found clusters every cell's value is written; above, the
    cells are colour only, with a colour bar (the values are in confusion.csv)."""
    from reports import plots

    def drawn(n_rows: int):
        rng = np.random.default_rng(0)
        table = pd.DataFrame(rng.random((n_rows, 3)), columns=["a", "b", "c"])
        fig = plots.confusion_heatmap(table, "t")
        found = (len(fig.axes[0].texts), len(fig.axes))
        plots.close(fig)
        return found

    assert drawn(plots.CONFUSION_VALUES_UP_TO) == (3 * plots.CONFUSION_VALUES_UP_TO, 1)
    assert drawn(plots.CONFUSION_VALUES_UP_TO + 1) == (0, 2)  # the heatmap and its colour bar

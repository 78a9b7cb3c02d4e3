"""Scores and the paper's Table I."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from motion.evaluation import confusion_table, purity, relabel, same_exemplars, scores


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

"""The memory budget of the dense steps: what they need, checked before they allocate."""

import pytest

from motion.baselines.registry import BY_ID
from motion.similarity.memory import (
    GB,
    MemoryBudgetError,
    check_fits,
    dense_bytes,
    fits,
    leveraged_candidates_cap,
    memory_budget,
    over_budget,
)


def test_the_budget_is_the_setting_else_a_share_of_the_physical_memory(monkeypatch):
    monkeypatch.setenv("MOTION_MEMORY_BUDGET_GB", "1.5")
    assert memory_budget() == int(1.5 * GB)
    monkeypatch.delenv("MOTION_MEMORY_BUDGET_GB")
    monkeypatch.setenv("MOTION_MAX_CONCURRENT", "1")
    alone = memory_budget()
    monkeypatch.setenv("MOTION_MAX_CONCURRENT", "4")
    assert memory_budget() == pytest.approx(alone / 4, rel=1e-6)
    assert 0 < alone < 2**50


@pytest.mark.parametrize("given", ["lots", "0", "-2"])
def test_a_budget_that_is_not_a_positive_number_is_refused_by_name(monkeypatch, given):
    monkeypatch.setenv("MOTION_MEMORY_BUDGET_GB", given)
    with pytest.raises(ValueError, match="MOTION_MEMORY_BUDGET_GB"):
        memory_budget()


def test_a_step_over_the_budget_is_stopped_naming_what_it_needs_and_the_budget():
    # AP at n = 50,000: 4 dense float64 arrays of 50,000 x 50,000, 74.5 GB
    assert dense_bytes(50_000, 4) == 4 * 8 * 50_000**2
    with pytest.raises(MemoryBudgetError) as raised:
        check_fits("ap_dmp", "ap", 50_000, budget=8 * GB)
    message = str(raised.value)
    assert message.startswith("ap_dmp at n = 50,000 segments needs about 74.5 GB")
    assert "memory budget of 8.0 GB" in message and "MOTION_MEMORY_BUDGET_GB" in message
    check_fits("ap_dmp", "ap", 10_000, budget=8 * GB)  # 3.0 GB: fits
    # exactly at the budget still fits
    check_fits(
        "hac_single_dmp", BY_ID["hac-single"].dense_arrays, 100, budget=dense_bytes(100, 1.5)
    )
    with pytest.raises(MemoryBudgetError):
        check_fits(
            "hac_single_dmp", BY_ID["hac-single"].dense_arrays, 101, budget=dense_bytes(100, 1.5)
        )


def test_leveraged_ap_takes_as_many_candidates_as_fit_beside_the_similarity():
    """At n = 20,000 on an 8 GB budget: dense AP needs 11.9 GB; the similarity 3.0 GB, and
    each candidate column 240 kB (S, R, A in float32), so about 21,000 columns fit: all n."""
    n = 20_000
    assert not fits("ap", n, budget=8 * GB) and fits("similarity", n, budget=8 * GB)
    assert leveraged_candidates_cap("ap_dmp", n, budget=8 * GB) == n
    budget = dense_bytes(n, 1) + 1000 * 12 * n + 5  # the similarity and 1000 columns
    assert leveraged_candidates_cap("ap_dmp", n, budget=budget) == 1000
    with pytest.raises(MemoryBudgetError, match="ap_dmp at n = 20,000 segments: leveraged AP"):
        leveraged_candidates_cap("ap_dmp", n, budget=dense_bytes(n, 1) + 12 * n)
    assert over_budget("hac_ward_dmp", BY_ID["hac-ward"].dense_arrays, n, budget=8 * GB) is None
    assert over_budget("spectral_dmp", BY_ID["spectral"].dense_arrays, n, budget=8 * GB).startswith(
        "spectral_dmp at n = 20,000 segments needs about 8.9 GB (3 dense 20,000 x 20,000"
    )

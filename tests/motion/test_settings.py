"""The settings dataclasses: bounds, normalisation, and where a value comes from."""

import inspect

import pytest
from hypothesis import given
from hypothesis import strategies as st

from motion.ap.engine import affinity_propagation
from motion.baselines import clusterers as baselines
from motion.baselines import registry as algorithms
from motion.models.datasets import check_dataset_defaults, dataset_tables
from motion.models.dmp import primitive as dmp
from motion.models.hmm import gaussian_hmm as hmm
from motion.settings import (
    APSettings,
    DMPSettings,
    HMMSettings,
    KMeansSettings,
    SegmentationSettings,
)


@pytest.mark.parametrize(
    "make, what",
    [
        (lambda: APSettings(damping=1.0), "damping must be >= 0.5, < 1, got 1.0"),
        (lambda: APSettings(damping=0.4), "damping must be >= 0.5"),
        (
            lambda: APSettings(preference="high"),
            "preference 'high' is not 'median', 'min', 'silhouette', 'merged' or a number",
        ),
        (lambda: APSettings(preference="nan"), "preference 'nan' is not a finite number"),
        (lambda: APSettings(retry_adaptive=1), "retry_adaptive must be true or false"),
        (lambda: DMPSettings(n_basis=0), "n_basis must be >= 1, got 0"),
        (lambda: DMPSettings(n_basis=2.5), "n_basis must be a whole number"),
        (lambda: DMPSettings(ridge=-1), "ridge must be >= 0"),
        (lambda: HMMSettings(tol=0), "tol must be > 0"),
        (lambda: HMMSettings(n_states=True), "n_states must be a number"),
        (lambda: KMeansSettings(init="best"), "init must be one of 'k-means++', 'random'"),
        (lambda: SegmentationSettings(threshold=float("inf")), "threshold must be finite"),
        (lambda: DMPSettings(n_basis=float("inf")), "n_basis must be finite"),
        (lambda: DMPSettings(n_basis=float("nan")), "n_basis must be finite"),
    ],
)
def test_a_setting_that_cannot_work_is_refused_by_name(make, what):
    with pytest.raises(ValueError, match=r"^" + what.replace("+", r"\+").replace("(", r"\(")):
        make()


def test_values_are_normalised():
    assert DMPSettings(n_basis=8.0, ridge=1).params() == {
        "n_basis": 8,
        "ridge": 1.0,
        "canonical": "second-order",
    }
    assert type(DMPSettings(ridge=1).ridge) is float
    assert APSettings(preference=-0.73).preference == -0.73
    assert APSettings(preference="-0.73").preference == -0.73  # text parsed once, here
    assert APSettings(preference=" median ").preference == "median"


def test_resolution_order_given_then_model_table_then_defaults_then_library():
    defaults = {"damping": 0.8, "max_iter": 500, "dmp": {"damping": 0.7, "preference": "-2"}}
    dmp_branch = APSettings.resolve(defaults, "dmp", max_iter=300)
    assert (dmp_branch.damping, dmp_branch.max_iter, dmp_branch.preference) == (0.7, 300, -2.0)
    hmm_branch = APSettings.resolve(defaults, "hmm")
    assert (hmm_branch.damping, hmm_branch.max_iter, hmm_branch.preference) == (0.8, 500, "median")
    assert APSettings.resolve({}) == APSettings()


@given(damping=st.floats(0.5, 0.999), n_basis=st.integers(1, 50))
def test_resolution_returns_what_the_table_holds(damping, n_basis):
    defaults = {"dmp": {"damping": damping, "n_basis": n_basis}}
    assert APSettings.resolve(defaults, "dmp").damping == damping
    assert DMPSettings.resolve(defaults, "dmp").n_basis == n_basis
    assert APSettings.resolve(defaults, "hmm").damping == APSettings.damping


def test_the_library_functions_default_to_the_settings():
    """The keyword defaults of the math functions are the settings' fields (one source)."""

    def defaults(function):
        return {
            name: p.default
            for name, p in inspect.signature(function).parameters.items()
            if p.default is not inspect.Parameter.empty
        }

    ap = defaults(affinity_propagation)
    for name in ("preference", "damping", "max_iter", "convergence_iter"):
        assert ap[name] == getattr(APSettings, name)
    assert defaults(dmp.fit_dmp) == {**DMPSettings().params(), "channels": ()}
    assert defaults(hmm.fit_hmm) == HMMSettings().fit_options()
    assert defaults(baselines.kmeans) == KMeansSettings().params()


def test_every_baseline_setting_is_a_data_set_default_of_its_branches():
    for baseline in algorithms.BASELINES:
        tables = [t for t, classes in dataset_tables().items() if baseline.settings in classes]
        if baseline.settings.names():
            assert "defaults" in tables, baseline.id
            assert "defaults.dmp" in tables, baseline.id  # every baseline applies to DMPs
            if baseline.needs == algorithms.DISTANCES:
                assert "defaults.hmm" in tables, baseline.id


def test_dataset_defaults_problems_name_the_table_and_key():
    problems = check_dataset_defaults({"damping": 2, "hmm": {"n_basis": 3}, "dmp": 4})
    assert "[defaults] damping must be >= 0.5, < 1, got 2.0" in problems
    assert any(p.startswith("[defaults.dmp] must be a table") for p in problems)
    assert any(p.startswith("[defaults.hmm] n_basis = 3 is not a setting") for p in problems)
    assert check_dataset_defaults({"damping": 0.8, "hmm": {"n_states": 3}}) == []

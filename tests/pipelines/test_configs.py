"""The Dagster configs derive from motion.settings: same fields, empty = the data set's
default, else the library's; bad values fail with the field's name."""

import dagster as dg
import pydantic
import pytest

from assets_defs import config as configs
from assets_defs.config import config_class
from motion.models import MODEL_IDS
from motion.settings import APSettings, KMeansSettings, Settings
from pipelines.definitions import defs


class Source:
    """Stands in for a Dataset or a Similarity: anything with the data set's defaults."""

    def __init__(self, defaults):
        self.defaults = defaults


def asset_configs():
    for asset in defs.assets:
        if isinstance(asset, dg.AssetsDefinition):
            config_type = config_class(asset)
            if config_type is not None:
                yield asset.key.to_user_string(), config_type


# config fields named like a setting that are not that setting: the seeds of the subset
# check's subsets and of the member that generated_<model> compares with the exemplar
NOT_A_SETTING = {
    (f"{asset}_{model}", "seed")
    for asset in ("subset_then_full", "generated")
    for model in MODEL_IDS
}


def test_every_setting_field_of_an_asset_config_comes_from_its_settings_class():
    """No asset config repeats a library default by hand: a field named like a setting is
    built from that setting's class, and empty (= data set default, else library default)."""
    names = {name for cls in Settings.__subclasses__() for name in cls.names()}
    seen = 0
    for asset, config_type in asset_configs():
        own = {n for cls in getattr(config_type, "settings_classes", ()) for n in cls.names()}
        for name in names & set(config_type.model_fields):
            if (asset, name) in NOT_A_SETTING:
                continue
            assert name in own, (asset, name)
            assert config_type.model_fields[name].default is None, (asset, name)
            seen += 1
    assert seen > 40  # the segmentation, models, similarities, AP and baselines all have them


def test_the_configs_of_ap_and_kmeans_have_the_settings_fields():
    ap = dict(asset_configs())["ap_dmp"]
    assert set(APSettings.names()) | {"incremental", "level"} == set(ap.model_fields)
    # the models whose distances go to a Dask cluster: their AP's columns of candidate pairs too
    for model in ("hmm", "dtw", "rocket"):
        fields = set(dict(asset_configs())[f"ap_{model}"].model_fields)
        assert fields == set(ap.model_fields) | {"scheduler_address"}
    kmeans = dict(asset_configs())["kmeans_dmp"]
    assert set(KMeansSettings.names()) | {"n_clusters"} == set(kmeans.model_fields)
    sweep = dict(asset_configs())["preference_sweep_dmp"]
    assert "preference" not in sweep.model_fields and "damping" in sweep.model_fields


def test_an_empty_field_takes_the_data_set_default_then_the_library_default():
    source = Source({"damping": 0.8, "dmp": {"preference": "-3", "init": "random"}})
    ap = configs.APConfig().settings(APSettings, source, "dmp")
    assert (ap.damping, ap.preference, ap.max_iter) == (0.8, -3.0, APSettings.max_iter)
    given = configs.APConfig(damping=0.6).settings(APSettings, source, "dmp")
    assert given.damping == 0.6
    kmeans_config = configs.BASELINE_CONFIGS[KMeansSettings]
    assert kmeans_config().settings(KMeansSettings, source, "dmp").init == "random"
    assert kmeans_config(init="k-means++").settings(KMeansSettings, source, "dmp").init == (
        "k-means++"
    )


def test_a_bad_value_names_the_field_and_the_bound():
    with pytest.raises(
        pydantic.ValidationError, match=r"(?s)damping.*must be >= 0.5, < 1, got 1.2"
    ):
        configs.APConfig(damping=1.2)
    with pytest.raises(
        pydantic.ValidationError, match="is not 'median', 'min', 'silhouette', 'merged' or a number"
    ):
        configs.APConfig(preference="banana")
    with pytest.raises(ValueError, match=r"kmeans_dmp.n_runs = 0: must be >= 1, got 0"):
        configs.check_run_config(
            {"ops": {"kmeans_dmp": {"config": {"n_runs": 0}}}},
            [a for a in defs.assets if isinstance(a, dg.AssetsDefinition)],
        )

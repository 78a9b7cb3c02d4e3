"""A user's choice of motion models: which ids a choice expands to, where it comes from
(--models, $MOTION_MODELS, dataset.toml, every model), the asset selection it gives, the
sensor's and schedule's requests, and the cross-model inputs of a run that leaves models out.
The whole runs of a choice are `make run MODELS=dmp,hmm` (test_end_to_end), the daemon's sensor
on a dataset.toml choice (test_browser) and the CLI under $MOTION_MODELS (test_dask)."""

import shutil
from types import SimpleNamespace

import dagster as dg
import pytest

from motion.data.capture import CaptureError
from motion.models import MODEL_BY_ID, MODEL_IDS, chosen_models
from motion.models.datasets import dataset_models
from pipelines.definitions import ASSETS, asset_selection_for, dataset_sensor
from resources.model_choice import ENVIRONMENT, environment_models, model_choice
from resources.stored_values import models_in_run
from tests.conftest import SHARED_ASSETS


def test_a_model_brings_the_models_it_uses():
    assert chosen_models(["rocket", "dmp"]) == (("dmp", "rocket"), ())  # registry order
    fused = MODEL_BY_ID["fused"]
    models, added = chosen_models(["fused"])
    assert set(models) == {"fused", *fused.uses, *fused.library_uses}
    assert "fused" not in added and set(added) == set(models) - {"fused"}


@pytest.mark.parametrize("names", [["dmp", "lstm"], []])
def test_an_unknown_or_empty_choice_is_refused_naming_the_models(names):
    with pytest.raises(ValueError, match="the models are dmp, hmm"):
        chosen_models(names)


def write_toml(folder, text):
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "dataset.toml").write_text(text)
    return folder


def test_the_command_line_wins_over_the_environment_over_the_toml(tmp_path, monkeypatch):
    folder = write_toml(tmp_path / "set", 'models = ["trajectory"]\n')
    monkeypatch.delenv(ENVIRONMENT, raising=False)
    assert model_choice(tmp_path / "elsewhere").models == MODEL_IDS  # no toml: every model
    from_toml = model_choice(folder)
    assert from_toml.models == ("trajectory",) and from_toml.source.endswith("dataset.toml")
    monkeypatch.setenv(ENVIRONMENT, "hmm, dmp")
    assert model_choice(folder).models == ("dmp", "hmm")
    assert model_choice(folder).source == f"${ENVIRONMENT}"
    assert model_choice(folder, given="rocket").models == ("rocket",)
    with pytest.raises(ValueError, match="--models: unknown model"):
        model_choice(folder, given="rockets")
    monkeypatch.setenv(ENVIRONMENT, "dmp,hm")
    with pytest.raises(ValueError, match=r"\$MOTION_MODELS.*unknown model\(s\) \['hm'\]"):
        environment_models()


@pytest.mark.parametrize(
    "line, problem",
    [('models = "dmp"', "must be a list"), ("models = []", "must be a list"),
     ('models = ["dmp", "hmms"]', r"unknown model\(s\) \['hmms'\]")],
)  # fmt: skip
def test_a_bad_models_line_names_the_file(tmp_path, line, problem):
    folder = write_toml(tmp_path / "set", line + "\n")
    with pytest.raises(CaptureError, match=f"{folder / 'dataset.toml'}: models.*{problem}"):
        dataset_models(folder)


def test_the_selection_leaves_out_the_other_models_branches_only():
    names = {key.to_user_string() for key in asset_selection_for(("dmp", "hmm"))}
    every = {key.to_user_string() for asset in ASSETS for key in asset.keys}
    left_out = every - names
    assert SHARED_ASSETS <= names
    assert {"ap_dmp", "experiments_hmm", "motion_library_hmm"} <= names
    assert {"rocket_models", "ap_rocket", "experiments_fused", "generated_dtw"} <= left_out
    assert all(not name.endswith(("_dmp", "_hmm")) for name in left_out)
    assert asset_selection_for(MODEL_IDS) is None  # every model: the whole graph


def test_the_sensor_requests_the_models_of_the_data_sets_toml(tmp_path, blocks_path, monkeypatch):
    monkeypatch.delenv(ENVIRONMENT, raising=False)
    monkeypatch.setenv("MOTION_DATA_DIR", str(tmp_path / "data"))
    shutil.copytree(blocks_path, tmp_path / "data" / "blocks")
    shutil.copytree(blocks_path, tmp_path / "data" / "chosen")
    toml = tmp_path / "data" / "chosen" / "dataset.toml"
    toml.write_text('models = ["hmm"]\n' + toml.read_text())
    shutil.copytree(blocks_path, tmp_path / "data" / "broken")  # a toml that cannot be read
    (tmp_path / "data" / "broken" / "dataset.toml").write_text("models = [\n")
    result = dataset_sensor(dg.build_sensor_context(instance=dg.DagsterInstance.ephemeral()))
    requests = {request.partition_key: request for request in result.run_requests}
    assert requests["blocks"].asset_selection is None
    assert requests["blocks"].tags["motion.models"] == ",".join(MODEL_IDS)
    chosen = {key.to_user_string() for key in requests["chosen"].asset_selection}
    assert "ap_hmm" in chosen and "ap_dmp" not in chosen and "results" in chosen
    assert requests["chosen"].tags["motion.models"] == "hmm"
    # every model, as run_all does: its capture fails naming the file (resources.model_choice)
    assert requests["broken"].asset_selection is None
    assert requests["broken"].tags["motion.models"] == ",".join(MODEL_IDS)


def run_of(names):
    selection = None if names is None else {dg.AssetKey(name) for name in names}
    return SimpleNamespace(asset_selection=selection)


def test_the_models_of_a_run_are_those_its_selection_touches(monkeypatch):
    monkeypatch.delenv(ENVIRONMENT, raising=False)
    assert models_in_run(run_of(None)) is None  # the whole job
    assert models_in_run(run_of(["capture", "dmp_models", "ap_hmm", "results"])) == {"dmp", "hmm"}
    assert models_in_run(run_of(["results", "results_report"])) is None  # stored values, all
    monkeypatch.setenv(ENVIRONMENT, "rocket")
    assert models_in_run(run_of(None)) == {"rocket"}  # the job as $MOTION_MODELS restricts it


def test_run_all_refuses_a_bad_choice_but_not_a_data_set_with_a_bad_toml(tmp_path, monkeypatch):
    from pipelines.run_all import Refused, chosen_models, parse_arguments

    monkeypatch.delenv(ENVIRONMENT, raising=False)
    monkeypatch.setenv("MOTION_DATA_DIR", str(tmp_path))
    write_toml(tmp_path / "good", 'models = ["hmm"]\n')
    write_toml(tmp_path / "bad", 'models = ["hmm"]\n[defaults]\nno_such_setting = 1\n')
    choices = chosen_models(["good", "bad"], None)
    assert choices["good"].models == ("hmm",)
    assert choices["bad"].models == MODEL_IDS  # its capture names the problem; the rest runs
    with pytest.raises(Refused, match="run_all: --models: unknown model"):
        chosen_models(["good"], "hmm,rockets")
    with pytest.raises(SystemExit):  # --models with --select: name the assets instead
        parse_arguments(["--models", "dmp", "--select", "ap_dmp"])

"""Settings given to `dmp_models` in the launchpad reach everything built on those DMPs: the
library file, the experiments' feature variants and the regeneration, not the data set's
defaults again."""

import dagster as dg
import mlflow
import pytest

from assets_defs.capture import capture
from assets_defs.segments import segments
from motion.library import load_library
from motion.models import MODEL_BY_ID
from motion.settings import DMPSettings
from pipelines.definitions import model_assets
from resources.ap_messages import APMessageStore
from resources.mlflow_tracking import MLflowTracking
from resources.paths import library_dir
from resources.stored_values import StoredValues
from tests.conftest import mlflow_store

GIVEN = {"n_basis": 7, "ridge": 0.05}


@pytest.fixture(scope="module")
def launched(tmp_path_factory):
    assert GIVEN["n_basis"] != DMPSettings.n_basis and GIVEN["ridge"] != DMPSettings.ridge
    folder = tmp_path_factory.mktemp("launchpad")
    uri = mlflow_store(folder)
    instance = dg.DagsterInstance.ephemeral()
    instance.add_dynamic_partitions("datasets", ["blocks"])
    wanted = {"dmp_models", "dmp_similarity", "ap_dmp", "experiments_dmp", "generated_dmp"}
    wanted.add("motion_library_dmp")
    assets = model_assets(MODEL_BY_ID["dmp"])  # the branch; ``wanted`` of it run
    chosen = [key for a in assets for key in a.keys if key.to_user_string() in wanted]
    result = dg.materialize(
        [capture, segments, *assets],
        selection=[capture.key, segments.key, *chosen],
        partition_key="blocks",
        run_config={"ops": {"dmp_models": {"config": GIVEN}}},
        resources={
            "mlflow": MLflowTracking(tracking_uri=uri),
            "ap_messages": APMessageStore(base_dir=str(folder / "messages")),
            "io_manager": StoredValues(base_dir=str(folder / "storage")),
        },
        instance=instance,
    )
    assert result.success
    return result, uri


def test_the_library_file_holds_the_launchpad_fit(launched):
    library = load_library(library_dir() / "blocks-dmp.json")
    assert library.settings.dmp.n_basis == GIVEN["n_basis"]
    assert library.settings.dmp.ridge == GIVEN["ridge"]
    assert library.entries[0].dmp.n_basis == GIVEN["n_basis"]  # the exemplar DMP, too


def test_the_feature_variants_differ_from_the_launchpad_fit_in_their_own_field(launched):
    result, _ = launched
    rows = result.output_for_node("experiments_dmp").rows
    by_variant = rows.groupby("features").first()
    assert by_variant.loc["start-goal", "n_basis"] == GIVEN["n_basis"]
    assert by_variant.loc["start-goal", "ridge"] == GIVEN["ridge"]
    assert by_variant.loc["n_basis=5", "n_basis"] == 5
    assert by_variant.loc["n_basis=5", "ridge"] == GIVEN["ridge"]
    assert by_variant.loc["ridge=0.01", "n_basis"] == GIVEN["n_basis"]


def test_the_regeneration_uses_the_launchpad_n_basis(launched):
    _, uri = launched
    client = mlflow.MlflowClient(tracking_uri=uri)
    experiment = client.get_experiment_by_name("motion-prototypes")
    (run,) = client.search_runs([experiment.experiment_id], "tags.algorithm = 'generation'")
    assert run.data.params["n_basis"] == str(GIVEN["n_basis"])


def test_each_exemplar_dmp_is_fitted_once_for_generation_and_library(launched):
    """generated_dmp fits the exemplars' generation DMPs; the library stores those objects."""
    import numpy as np

    result, _ = launched
    generation = result.output_for_node("generated_dmp")
    library = result.output_for_node("motion_library_dmp")
    assert generation.exemplars == tuple(e.exemplar for e in library.entries)
    for dmp, entry in zip(generation.dmps, library.entries, strict=True):
        assert entry.dmp is dmp or np.array_equal(entry.dmp.weights, dmp.weights)
        assert dmp.n_basis == GIVEN["n_basis"]

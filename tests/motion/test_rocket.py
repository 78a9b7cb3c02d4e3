"""The rocket model: MiniRocket features (sktime) of the standardised trajectories, standardised
and reduced by PCA; the fitted transform kept as plain arrays, so that a library turns a new
recording into the same features in another process."""

import json
import subprocess
import sys

import numpy as np
import pytest

from motion.data.segmentation import SegmentationSettings, segment_dataset
from motion.data.standardise import Standardiser
from motion.library import (
    library_from_dataset,
    load_library,
    recognize,
    save_library,
    segmentation_for,
)
from motion.models.rocket.minirocket import RocketTransform, fit_rocket, series_panel
from motion.models.rocket.record import fit_rocket_features
from motion.settings import RocketSettings


@pytest.fixture(scope="module")
def panel():
    """40 random-walk series of 3 channels and 30 frames, two kinds (rising, falling)."""
    rng = np.random.default_rng(0)
    walks = rng.normal(0, 1, (40, 3, 30)).cumsum(axis=2)
    walks[:20] += np.linspace(0, 10, 30)
    walks[20:] -= np.linspace(0, 10, 30)
    return walks.astype(np.float32)


def test_the_kernel_features_are_sktimes_minirocket(panel):
    from sktime.transformations.rocket import MiniRocketMultivariate

    transform, _ = fit_rocket(panel, 840, 5, seed=3)
    reference = MiniRocketMultivariate(num_kernels=840, random_state=3).fit_transform(panel)
    assert np.array_equal(transform.raw_features(panel), np.asarray(reference, dtype=np.float32))


def test_the_features_are_scikit_learns_scaler_then_pca(panel):
    from sklearn.decomposition import PCA
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler

    transform, features = fit_rocket(panel, 840, 5, seed=3)
    raw = transform.raw_features(panel).astype(float)
    # a feature constant over the panel is scaled by 1 here, by 1 in scikit-learn too
    reference = make_pipeline(StandardScaler(), PCA(5, svd_solver="full")).fit_transform(raw)
    assert features.shape == (40, 5)
    assert np.allclose(features, reference, atol=1e-9)
    # the stored transform gives the fit's features to the last bit (the fit computes them in
    # place, the transform afresh)
    assert np.array_equal(transform(panel), features)
    assert np.array_equal(transform.reduce(raw), features)


def test_a_variance_share_keeps_the_fewest_components_that_explain_it(panel):
    transform, features = fit_rocket(panel, 840, 0.9, seed=0)
    assert 1 <= features.shape[1] < 40
    assert transform.n_features == features.shape[1]


def test_the_same_seed_gives_the_same_features_and_another_seed_others(panel):
    first = fit_rocket(panel, 840, 5, seed=1)[1]
    assert np.array_equal(first, fit_rocket(panel, 840, 5, seed=1)[1])
    assert not np.allclose(np.abs(first), np.abs(fit_rocket(panel, 840, 5, seed=2)[1]))


def test_the_transform_round_trips_through_json_exactly(panel):
    transform, _ = fit_rocket(panel, 840, 5, seed=0)
    again = RocketTransform.from_dict(json.loads(json.dumps(transform.to_dict())))
    assert np.array_equal(again(panel), transform(panel))
    for name, value in transform.kernels.items():
        assert again.kernels[name].dtype == value.dtype and np.array_equal(
            again.kernels[name], value
        )


@pytest.mark.parametrize(
    "change, what",
    [
        (lambda d: d["kernels"]["biases"].pop(), "kernels.biases"),
        (lambda d: d["components"][0].pop(), "components: not an array"),
        (lambda d: [row.pop() for row in d["components"]], "components has shape"),
        (lambda d: d.pop("pca_mean"), "pca_mean: missing"),
        (lambda d: d["feature_scale"].__setitem__(0, 0.0), "a scale is not > 0"),
        (lambda d: d["kernels"]["dilations"].append(3), "channel combinations"),
    ],
)
def test_a_damaged_transform_is_refused_by_name(panel, change, what):
    data = fit_rocket(panel, 840, 5, seed=0)[0].to_dict()
    change(data)
    with pytest.raises(ValueError, match=what):
        RocketTransform.from_dict(data)


def test_too_few_frames_for_minirocket_are_refused():
    with pytest.raises(ValueError, match="at least 9 frames"):
        series_panel([np.zeros((20, 2))], Standardiser(np.zeros(2), np.ones(2)), 8)


def test_a_library_reloaded_in_a_fresh_process_gives_the_pipelines_features(blocks, tmp_path):
    """The training segments' features from the stored transform in another process equal the
    model's own (the pipeline's rocket_models), and each recording comes back in its cluster."""
    from tests.conftest import PROJECT_DIR

    library = library_from_dataset(blocks, "rocket")
    path = save_library(library, tmp_path / "blocks-rocket.json")
    segments = segment_dataset(blocks, segmentation_for(blocks) or SegmentationSettings())
    features = fit_rocket_features(segments, RocketSettings.resolve(blocks.defaults, "rocket"))
    code = (
        "import json, sys\n"
        "from motion.models.datasets import load_dataset\n"
        "from motion.library import load_library\n"
        "from motion.models.rocket.record import represent\n"
        "from motion.data.segmentation import SegmentationSettings, segment_dataset\n"
        f"library = load_library({str(path)!r})\n"
        f"dataset = load_dataset({str(blocks.path)!r})\n"
        "segments = segment_dataset(dataset, library.settings.segmentation or "
        "SegmentationSettings())\n"
        "print(json.dumps([represent(library.settings, s).tolist() for s in segments]))\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], cwd=PROJECT_DIR, capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stderr
    assert np.allclose(json.loads(done.stdout), features.features, atol=1e-6)
    reloaded = load_library(path)
    table = recognize(reloaded, blocks.recordings)
    member_of = {m: e.cluster for e in reloaded.entries for m in e.members}
    assert [member_of[s] for s in table["segment"]] == table["cluster"].tolist()
    assert not table["novel"].any()


def test_a_library_whose_stored_features_do_not_fit_its_transform_is_refused(blocks, tmp_path):
    from motion.library import LibraryError

    path = save_library(library_from_dataset(blocks, "rocket"), tmp_path / "lib.json")
    data = json.loads(path.read_text())
    data["entries"][0]["representations"]["rocket"].pop()
    path.write_text(json.dumps(data))
    with pytest.raises(LibraryError, match=r"entry 0 \(cluster 0\): representations.rocket has"):
        load_library(path)
    del data["settings"]["transforms"]
    path.write_text(json.dumps(data))
    with pytest.raises(LibraryError, match="settings.transforms.rocket: missing"):
        load_library(path)

"""The AP message store: a warm start never changes the answer, so messages are reused only
from converged runs and only for segments whose similarities are exactly the same."""

import numpy as np

from motion.ap.engine import affinity_propagation
from motion.data.segmentation import SegmentationSettings, segment_dataset
from motion.importers.uea import import_ts
from motion.models.datasets import load_dataset
from motion.models.dmp.primitive import feature_matrix, fit_dmp
from motion.similarity.matrices import negative_euclidean
from resources.ap_messages import APMessageStore
from tests.conftest import SHARED_DATA_DIR

SETTINGS = {"preference": "median", "damping": 0.9}


def similarity(n: int, seed: int = 0) -> np.ndarray:
    points = np.random.default_rng(seed).normal(size=(n, 2))
    return -((points[:, None, :] - points[None, :, :]) ** 2).sum(-1)


def saved_store(tmp_path, S, ids, converged=True):
    store = APMessageStore(base_dir=str(tmp_path))
    result = affinity_propagation(S, return_messages=True)
    store.save("ap_dmp", "set", SETTINGS, ids, S, result.messages, converged)
    return store, result


def test_same_similarity_warm_starts_from_the_saved_messages(tmp_path):
    S, ids = similarity(12), [f"s{i}" for i in range(12)]
    store, result = saved_store(tmp_path, S, ids)
    (R, A), carried = store.warm_start("ap_dmp", "set", SETTINGS, ids, S.copy())
    assert carried == 12
    assert np.array_equal(R, result.messages[0]) and np.array_equal(A, result.messages[1])


def test_another_similarity_for_the_same_segments_starts_cold(tmp_path):
    """E.g. the HMM distance with other samples, or a recording whose data changed."""
    S, ids = similarity(12), [f"s{i}" for i in range(12)]
    store, _ = saved_store(tmp_path, S, ids)
    changed = S.copy()
    changed[3, 4] = changed[4, 3] = S[3, 4] * 1.000001
    assert store.warm_start("ap_dmp", "set", SETTINGS, ids, changed) is None
    assert store.warm_start("ap_dmp", "set", {**SETTINGS, "damping": 0.8}, ids, S) is None


def test_incremental_new_segments_start_at_zero_next_to_the_carried_ones(tmp_path):
    S_all = similarity(14)
    old_ids = [f"s{i}" for i in range(12)]
    store, result = saved_store(tmp_path, S_all[:12, :12], old_ids)
    ids = [*old_ids, "s12", "s13"]
    assert store.warm_start("ap_dmp", "set", SETTINGS, ids, S_all) is None  # only when asked
    (R, A), carried = store.warm_start("ap_dmp", "set", SETTINGS, ids, S_all, partial=True)
    assert carried == 12
    assert np.array_equal(R[:12, :12], result.messages[0])
    assert not R[12:].any() and not R[:, 12:].any() and not A[12:].any()


def test_a_run_that_did_not_converge_leaves_nothing_to_warm_start_from(tmp_path):
    S, ids = similarity(12), [f"s{i}" for i in range(12)]
    store, result = saved_store(tmp_path, S, ids)
    assert store.warm_start("ap_dmp", "set", SETTINGS, ids, S) is not None
    store.save("ap_dmp", "set", SETTINGS, ids, S, result.messages, converged=False)
    assert store.warm_start("ap_dmp", "set", SETTINGS, ids, S) is None
    assert list(tmp_path.rglob("*.npz")) == []


def test_a_warm_start_gives_the_cold_answer_on_every_shared_data_set(tmp_path, blocks_path):
    """The default warm start (same segments, same matrix) never changes the answer."""
    natops = tmp_path / "natops"
    import_ts(sorted((SHARED_DATA_DIR / "natops").glob("NATOPS_*.ts")), natops)
    folders = [blocks_path, blocks_path.parent / "lasa", blocks_path.parent / "lasa_multi", natops]
    for folder in folders:
        dataset = load_dataset(folder)
        keys = ("threshold", "window", "min_length", "pad")
        settings = SegmentationSettings(
            **{k: dataset.defaults[k] for k in keys if k in dataset.defaults}
        )
        segments = segment_dataset(dataset, settings)
        S = negative_euclidean(feature_matrix([fit_dmp(s.times, s.values) for s in segments]))
        ids = [s.segment_id for s in segments]
        store = APMessageStore(base_dir=str(tmp_path / "messages"))
        cold = affinity_propagation(S, return_messages=True)
        store.save("ap_dmp", folder.name, SETTINGS, ids, S, cold.messages, cold.converged)
        (R, A), carried = store.warm_start("ap_dmp", folder.name, SETTINGS, ids, S)
        warm = affinity_propagation(S, init_messages=(R, A))
        assert carried == len(ids)
        assert np.array_equal(warm.labels, cold.labels), folder.name
        assert np.array_equal(warm.exemplars, cold.exemplars), folder.name

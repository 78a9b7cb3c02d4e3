"""The AP message store: a warm start never changes the answer, so messages are reused only
from converged runs and only for segments whose similarities are exactly the same."""

import numpy as np

from motion.affinity import affinity_propagation
from pipelines.messages import APMessageStore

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


def test_new_segments_start_at_zero_next_to_the_carried_ones(tmp_path):
    S_all = similarity(14)
    old_ids = [f"s{i}" for i in range(12)]
    store, result = saved_store(tmp_path, S_all[:12, :12], old_ids)
    ids = [*old_ids, "s12", "s13"]
    (R, A), carried = store.warm_start("ap_dmp", "set", SETTINGS, ids, S_all)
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

"""The dense similarity's `negative_distances` metadata counts the off-diagonal distances below
0 before the model's scaling (the HMM's eq. (4) estimates it then takes as 0)."""

import numpy as np

from assets_defs.models import negative_distances
from motion.models import Similarities
from motion.models.hmm.distance import scale_distances


def test_negative_distances_are_counted_before_the_scaling_and_off_the_diagonal():
    rng = np.random.default_rng(3)
    points = rng.normal(size=(9, 2))
    unscaled = np.linalg.norm(points[:, None] - points[None], axis=-1)
    unscaled[2, 5] = unscaled[5, 2] = -0.3
    unscaled[0, 1] = -1e-4  # one side only: counted once
    unscaled[4, 4] = -1.0  # the diagonal is no pair
    S = -scale_distances(unscaled, "self-tuning")  # every entry <= 0 after the scaling
    off = -S[~np.eye(9, dtype=bool)]
    assert negative_distances(Similarities(S, None, unscaled), off) == 3
    # no unscaled distances (DMP, trajectory): the distances behind S are -S itself
    S_plain = -np.abs(unscaled)
    S_plain[3, 6] = S_plain[6, 3] = 0.5
    np.fill_diagonal(S_plain, 0.0)
    off_plain = -S_plain[~np.eye(9, dtype=bool)]
    assert negative_distances(Similarities(S_plain), off_plain) == 2

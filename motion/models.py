"""The registry of motion models: one entry per kind of model a segment becomes.

The ``id`` is the asset suffix (``dmp_models``, ``ap_dmp``, ...), the MLflow ``model`` tag and
the library's ``model``; ``features_tag`` the MLflow ``features`` tag of its clusterings;
``has_features`` whether it gives Euclidean feature vectors (Ward and K-means apply only then).
The pipeline builds the per-model assets (clusterings, sweep, subset check, evaluation, library,
asset checks) by looping over :data:`MOTION_MODELS`.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class MotionModel:
    id: str
    features_tag: str
    has_features: bool
    description: str


MOTION_MODELS = (
    MotionModel(
        "dmp",
        "paper",
        True,
        "Dynamic Movement Primitive per segment (motion.dmp); similarity: minus the Euclidean "
        "distance between the weight vectors",
    ),
    MotionModel(
        "hmm",
        "hmm",
        False,
        "diagonal Gaussian HMM per segment (motion.hmm); similarity: minus the symmetrised "
        "Monte-Carlo distance of eq. (4)",
    ),
)
MODEL_IDS = tuple(m.id for m in MOTION_MODELS)
MODEL_BY_ID = {m.id: m for m in MOTION_MODELS}

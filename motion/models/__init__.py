"""The registry of motion models: one room per kind of model a segment becomes.

Each model's registry record (``dmp/record.py``, ``hmm/record.py``, ``trajectory/record.py``,
``dtw/record.py``, ``rocket/record.py``, beside the model's maths in its room, and
``fused.py``) declares one :class:`MotionModel` as ``MODEL``: its settings (classes of
:mod:`motion.settings`, the one settings source), how segments become models (``fit``), how models
become the similarity S (n, n) and, where the model has them, Euclidean feature vectors
(``similarity``), the experiment variants beside the configured setting, and how the exemplar
library measures the distance of a new segment to each exemplar (``recognition``).

The ``id`` is the asset suffix (``<id>_models``, ``ap_<id>``, ...), the MLflow ``model`` tag,
the library's ``model`` and the ``dataset.toml`` sub-table ``[defaults.<id>]``. The pipeline
builds every per-model asset by looping over :data:`MOTION_MODELS`; nothing outside a model's
module names it. Adding a model: a room here with its ``record.py`` and ``MODEL``, its settings
class in :mod:`motion.settings`, and one line in :data:`MOTION_MODELS` (docs/development.md: "Adding
a motion model").
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from motion.data.segmentation import Segment
from motion.models._base import (
    ExperimentVariant,
    LibraryTransform,
    MotionModel,
    Progress,
    Recognition,
    Similarities,
    euclidean_recognition,
)
from motion.models.dmp.record import MODEL as DMP_MODEL
from motion.models.dtw.record import MODEL as DTW_MODEL
from motion.models.fused import MODEL as FUSED_MODEL
from motion.models.hmm.record import MODEL as HMM_MODEL
from motion.models.rocket.record import MODEL as ROCKET_MODEL
from motion.models.trajectory.record import MODEL as TRAJECTORY_MODEL

__all__ = [
    "MODEL_BY_ID",
    "MODEL_IDS",
    "MOTION_MODELS",
    "ExperimentVariant",
    "LibraryTransform",
    "MotionModel",
    "Progress",
    "Recognition",
    "Similarities",
    "euclidean_recognition",
    "fit_and_compare",
    "chosen_models",
    "in_dependency_order",
    "models_at",
]


MOTION_MODELS: tuple[MotionModel, ...] = (
    DMP_MODEL,
    HMM_MODEL,
    TRAJECTORY_MODEL,
    DTW_MODEL,
    ROCKET_MODEL,
    FUSED_MODEL,
)
MODEL_IDS = tuple(m.id for m in MOTION_MODELS)
MODEL_BY_ID = {m.id: m for m in MOTION_MODELS}


def models_at(models, indices) -> Any:
    """A model asset's value (a list or tuple of one model per segment, or an object with a
    ``subset(indices)`` method such as the fusion) restricted to the segments at
    ``indices``; TypeError naming the type for anything else."""
    if hasattr(models, "subset"):
        return models.subset(indices)
    if isinstance(models, (list, tuple)):
        return [models[int(i)] for i in indices]
    raise TypeError(
        f"{type(models).__name__} has no subset(indices): a model whose experiment variants "
        "read its models needs one for the research sample"
    )


def in_dependency_order(models: Sequence[MotionModel]) -> list[MotionModel]:
    """``models`` with every model after the models it ``uses``; ValueError on an unknown or
    circular use."""
    ordered: list[MotionModel] = []
    by_id = {m.id: m for m in models}

    def visit(model: MotionModel, path: tuple[str, ...]) -> None:
        if model in ordered:
            return
        if model.id in path:
            raise ValueError(f"models use each other in a circle: {' -> '.join(path)}")
        for used in model.uses:
            if used not in by_id:
                raise ValueError(f"model {model.id!r} uses {used!r}, which is not registered")
            visit(by_id[used], (*path, model.id))
        ordered.append(model)

    for model in models:
        visit(model, ())
    return ordered


def chosen_models(names: Sequence[str]) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """The models a run of ``names`` (model ids) materializes, in registry order, and those of
    them added because a named model uses them (the fusion fits on its components'
    similarities). ValueError naming the unknown ids and the registered ones."""
    unknown = [name for name in names if name not in MODEL_BY_ID]
    if unknown:
        raise ValueError(f"unknown model(s) {unknown}; the models are {', '.join(MODEL_IDS)}")
    if not names:
        raise ValueError(f"no model named; the models are {', '.join(MODEL_IDS)}")
    needed: set[str] = set()
    pending = list(names)
    while pending:  # the models they use, and whose fitted models their libraries reuse
        name = pending.pop()
        if name not in needed:
            needed.add(name)
            pending += [*MODEL_BY_ID[name].uses, *MODEL_BY_ID[name].library_uses]
    chosen = tuple(m for m in MODEL_IDS if m in needed)
    return chosen, tuple(m for m in chosen if m not in names)


def fit_and_compare(
    model: MotionModel, segments: Sequence[Segment], defaults: Mapping, channels=()
) -> dict[str, tuple[Any, Similarities]]:
    """Fit ``model`` and every model it uses on ``segments`` with a data set's ``defaults``
    (without the pipeline): {model id: (its models, its Similarities)}, in dependency order."""
    from motion.similarity.matrices import Similarity

    done: dict[str, tuple[Any, Similarities]] = {}
    for current in in_dependency_order([MODEL_BY_ID[m] for m in model.uses] + [model]):
        fit_settings, similarity_settings = current.resolve(defaults)
        upstream = {
            used: Similarity(used, done[used][1].matrix, segments, done[used][1].features, ())
            for used in current.uses
        }
        models = current.fit(segments, fit_settings, channels, None, upstream)
        done[current.id] = (models, current.similarity(models, segments, similarity_settings))
    return done

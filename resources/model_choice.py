"""Which motion models' branches a run materializes.

The first of these that is given decides, for every entry point that launches runs (`make
run` / ``run_all``, the sensor, the nightly schedule):

1. ``run_all --models dmp,rocket`` (``make run MODELS=dmp,rocket``);
2. ``$MOTION_MODELS``, the same comma-separated ids; where the definitions load it also
   restricts the job ``everything`` (the CLI's ``dagster job execute -j everything``, the UI's
   launchpad of that job, the daemon's sensor and schedule);
3. the data set's ``models = ["dmp", "hmm"]`` in its ``dataset.toml``;
4. every registered model.

A model that another chosen one uses is added, with a line saying so (``fused`` fits on its
components' similarities; its library reuses the HMMs). The run's asset selection is then
every asset but the other models' branches; the assets that compare models (``model_agreement``,
``results``) take the models the run materializes (resources.stored_values). In the UI the
same choice is also a selection: tick the model groups (and ``stages``, ``comparison``,
``report``) in the asset graph and *Materialize selected*. The CLI's ``dagster job execute``
reads ``$MOTION_MODELS`` only, not a data set's ``dataset.toml``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from motion.data.capture import CaptureError
from motion.models import MODEL_IDS, chosen_models
from motion.models.datasets import dataset_models

ENVIRONMENT = "MOTION_MODELS"


@dataclass(frozen=True)
class ModelChoice:
    """``models`` the ids a run materializes (registry order), ``added`` those among them that
    a named model needs, ``source`` where the choice came from (for the log)."""

    models: tuple[str, ...]
    added: tuple[str, ...] = ()
    source: str = "every model"

    @property
    def everything(self) -> bool:
        return self.models == MODEL_IDS

    def describe(self) -> str:
        """One line: the models and where the choice came from."""
        text = f"models {', '.join(self.models)} ({self.source})"
        if self.added:
            text += f"; {', '.join(self.added)} added: a chosen model uses it"
        return text


def parse_models(text: str, source: str) -> tuple[str, ...]:
    """``"dmp, rocket"`` -> ("dmp", "rocket"); ValueError naming ``source`` when empty."""
    names = tuple(name.strip() for name in text.split(",") if name.strip())
    if not names:
        raise ValueError(f"{source}: no model named; the models are {', '.join(MODEL_IDS)}")
    return names


def environment_models() -> tuple[str, ...]:
    """The models ``$MOTION_MODELS`` chooses, with what they use (every model when it is
    unset); ValueError naming the variable for an unknown id."""
    text = os.environ.get(ENVIRONMENT, "").strip()
    if not text:
        return MODEL_IDS
    try:
        return chosen_models(parse_models(text, f"${ENVIRONMENT}"))[0]
    except ValueError as error:
        raise ValueError(f"${ENVIRONMENT}={text!r}: {error}") from None


def model_choice(dataset_path: Path | None = None, given: str | None = None) -> ModelChoice:
    """The models a run of the data set at ``dataset_path`` materializes, ``given`` the
    command line's ``--models`` (None: not given). ValueError (naming the source) for an
    unknown model id; a bad ``dataset.toml`` raises its CaptureError."""
    if given is not None:
        names, source = parse_models(given, "--models"), "--models"
    elif os.environ.get(ENVIRONMENT, "").strip():
        names, source = parse_models(os.environ[ENVIRONMENT], f"${ENVIRONMENT}"), f"${ENVIRONMENT}"
    else:
        from_toml = dataset_models(dataset_path) if dataset_path is not None else None
        if from_toml is None:
            return ModelChoice(MODEL_IDS)
        names, source = from_toml, str(dataset_path / "dataset.toml")
    try:
        models, added = chosen_models(names)
    except ValueError as error:
        raise ValueError(f"{source}: {error}") from None
    return ModelChoice(models, added, source)


UNREADABLE_TOML = "its dataset.toml cannot be read"


def run_choice(dataset_path: Path, given: str | None = None) -> ModelChoice:
    """:func:`model_choice` for launching a run of the data set at ``dataset_path``: one whose
    ``dataset.toml`` cannot be read runs every model (source :data:`UNREADABLE_TOML`), so that
    its ``capture`` fails naming the file and the problem while other data sets go on.
    ValueError as model_choice's for an unknown model id."""
    try:
        return model_choice(dataset_path, given)
    except CaptureError:
        return ModelChoice(MODEL_IDS, source=UNREADABLE_TOML)

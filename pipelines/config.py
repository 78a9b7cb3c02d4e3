"""Config shared by several assets, and how a setting falls back to the data set's default.

A config field left at None means: the value in the data set's ``dataset.toml``, looked up in
the model's table ``[defaults.<model>]`` (``dmp``, ``hmm``) first, then in ``[defaults]``, else
the library default. Field names are the library's parameter names.
"""

from __future__ import annotations

import inspect
import math
from typing import Any

import dagster as dg
import pydantic
from pydantic import Field, field_validator

from motion.capture import Dataset


def resolve(value: Any, dataset: Dataset, key: str, fallback: Any, model: str | None = None):
    """``value`` if set, else the data set's default for ``key`` (the ``model``'s own table
    first), else ``fallback`` (see :meth:`motion.capture.Dataset.default`)."""
    return value if value is not None else dataset.default(key, fallback, model)


class APOptionsConfig(dg.Config):
    """AP's message-passing settings (defaults: Frey & Dueck's reference implementation)."""

    damping: float = Field(default=0.9, ge=0.5, lt=1.0, description="message damping in [0.5, 1)")
    max_iter: int = Field(default=1000, ge=1, description="iterations at most")
    convergence_iter: int = Field(
        default=100, ge=1, description="stop after this many iterations with unchanged exemplars"
    )
    retry_adaptive: bool = Field(
        default=True,
        description="repeat a run that did not converge with adaptive damping (at most once)",
    )

    def ap_options(self) -> dict:
        """damping, max_iter, convergence_iter and retry_adaptive as keyword arguments."""
        return {
            "damping": self.damping,
            "max_iter": self.max_iter,
            "convergence_iter": self.convergence_iter,
            "retry_adaptive": self.retry_adaptive,
        }


class APConfig(APOptionsConfig):
    """Affinity Propagation settings: the preference and the message-passing options."""

    preference: str | None = Field(
        default=None,
        description="'median', 'min' or a number such as '-2.5'; empty: the data set's default "
        "preference for this model from dataset.toml, else 'median'",
    )

    incremental: bool = Field(
        default=False,
        description="ap_* assets: warm-start from the last run's messages also when segments "
        "were added or removed (fewer iterations, but the answer can differ from a cold run's)",
    )

    @field_validator("preference")
    @classmethod
    def _preference_is_a_mode_or_a_number(cls, value: str | None) -> str | None:
        return None if value is None else check_preference(value)

    def options(self, dataset: Dataset, model: str) -> dict:
        """Keyword arguments for motion.affinity.affinity_propagation."""
        preference = resolve(self.preference, dataset, "preference", "median", model)
        return {"preference": check_preference(preference), **self.ap_options()}


def check_preference(value: Any) -> str:
    """``value`` as the text AP takes: 'median', 'min' or a finite number; else ValueError."""
    text = str(value).strip()
    if text in ("median", "min"):
        return text
    try:
        number = float(text)
    except ValueError:
        raise ValueError(f"{text!r} is not 'median', 'min' or a number such as '-2.5'") from None
    if not math.isfinite(number):
        raise ValueError(f"{text!r} is not a finite number")
    return text


def config_class(asset: dg.AssetsDefinition) -> type[dg.Config] | None:
    """The ``dagster.Config`` class of an asset's ``config`` argument, if it has one."""
    parameter = inspect.signature(asset.op.compute_fn.decorated_fn).parameters.get("config")
    if parameter is None or not isinstance(parameter.annotation, type):
        return None
    return parameter.annotation if issubclass(parameter.annotation, dg.Config) else None


def check_run_config(run_config: dict, assets: list[dg.AssetsDefinition]) -> None:
    """Validate every asset's config in ``run_config`` (the run's ``ops`` section) up front.

    Dagster checks config types when a run is launched, but bounds and value checks (damping
    in [0.5, 1), a preference that is not a number) only when the asset's own step starts,
    after every upstream step has run. The first step of a run calls this instead, so that a
    setting that cannot work fails the run at once, naming the asset and the field.
    """
    classes = {asset.key.to_user_string(): config_class(asset) for asset in assets}
    problems = []
    for name, section in sorted((run_config.get("ops") or {}).items()):
        config_type = classes.get(name)
        if config_type is None or not isinstance(section, dict):
            continue
        try:
            config_type(**(section.get("config") or {}))
        except pydantic.ValidationError as error:
            for item in error.errors():
                field = ".".join(str(part) for part in item["loc"]) or "config"
                message = item["msg"].removeprefix("Value error, ")
                problems.append(f"{name}.{field} = {item.get('input')!r}: {message}")
    if problems:
        raise ValueError("run config: " + "; ".join(problems))

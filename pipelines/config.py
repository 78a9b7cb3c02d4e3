"""Config shared by several assets, and how a setting falls back to the data set's default.

A config field left at None means: the value in the data set's ``dataset.toml``, looked up in
the model's table ``[defaults.<model>]`` (``dmp``, ``hmm``) first, then in ``[defaults]``, else
the library default. Field names are the library's parameter names.
"""

from __future__ import annotations

from typing import Any

import dagster as dg
from pydantic import Field

from motion.capture import Dataset


def resolve(value: Any, dataset: Dataset, key: str, fallback: Any, model: str | None = None):
    """``value`` if set, else the data set's default for ``key`` (the ``model``'s own table
    first), else ``fallback``."""
    if value is not None:
        return value
    model_defaults = dataset.defaults.get(model, {}) if model else {}
    if isinstance(model_defaults, dict) and key in model_defaults:
        return model_defaults[key]
    return dataset.defaults.get(key, fallback)


class APConfig(dg.Config):
    """Affinity Propagation settings (defaults: Frey & Dueck's reference implementation)."""

    preference: str | None = Field(
        default=None,
        description="'median', 'min' or a number such as '-2.5'; empty: the data set's default "
        "preference for this model from dataset.toml, else 'median'",
    )
    damping: float = Field(default=0.9, description="message damping in [0.5, 1)")
    max_iter: int = Field(default=1000, description="iterations at most")
    convergence_iter: int = Field(
        default=100, description="stop after this many iterations with unchanged exemplars"
    )

    def options(self, dataset: Dataset, model: str) -> dict:
        """Keyword arguments for motion.affinity.affinity_propagation."""
        return {
            "preference": str(resolve(self.preference, dataset, "preference", "median", model)),
            "damping": self.damping,
            "max_iter": self.max_iter,
            "convergence_iter": self.convergence_iter,
        }

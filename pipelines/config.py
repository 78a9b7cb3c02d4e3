"""Config shared by several assets, and how a setting falls back to the data set's default.

A config field left at None means: the value in the data set's ``dataset.toml`` ``[defaults]``
table if it has one, else the library default. Field names are the library's parameter names.
"""

from __future__ import annotations

from typing import Any

import dagster as dg
from pydantic import Field

from motion.capture import Dataset


def resolve(value: Any, dataset: Dataset, key: str, fallback: Any) -> Any:
    """``value`` if set, else ``dataset.defaults[key]`` if present, else ``fallback``."""
    if value is not None:
        return value
    return dataset.defaults.get(key, fallback)


class APConfig(dg.Config):
    """Affinity Propagation settings (defaults: Frey & Dueck's reference implementation)."""

    preference: str | None = Field(
        default=None,
        description="'median', 'min' or a number such as '-2.5'; empty: the data set's default "
        "preference from dataset.toml, else 'median'",
    )
    damping: float = Field(default=0.9, description="message damping in [0.5, 1)")
    max_iter: int = Field(default=1000, description="iterations at most")
    convergence_iter: int = Field(
        default=100, description="stop after this many iterations with unchanged exemplars"
    )

    def options(self, dataset: Dataset) -> dict:
        """Keyword arguments for motion.affinity.affinity_propagation."""
        return {
            "preference": str(resolve(self.preference, dataset, "preference", "median")),
            "damping": self.damping,
            "max_iter": self.max_iter,
            "convergence_iter": self.convergence_iter,
        }

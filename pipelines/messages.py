"""Where the ap_* assets keep AP's final messages (R, A) between materializations, so that the
next run on the same data set and settings starts from them (incremental AP) instead of zeros.

One ``.npz`` per asset, partition and settings (a hash of them names the file): R, A, the
segment ids they belong to and the settings themselves. Segments that stayed keep their
messages; new ones start at 0; removed ones are dropped.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import dagster as dg
import numpy as np
from pydantic import Field

from pipelines.settings import storage_dir


class APMessageStore(dg.ConfigurableResource):
    """Keeps AP messages under ``base_dir`` (empty: ``<Dagster storage>/ap_messages``)."""

    base_dir: str = Field(default="", description="folder for the saved messages")

    def _path(self, asset: str, partition: str, settings: dict) -> Path:
        root = Path(self.base_dir) if self.base_dir else storage_dir() / "ap_messages"
        key = hashlib.sha1(json.dumps(_jsonable(settings)).encode()).hexdigest()[:16]
        return root / asset / partition / f"{key}.npz"

    def warm_start(
        self, asset: str, partition: str, settings: dict, segment_ids: list[str]
    ) -> tuple[tuple[np.ndarray, np.ndarray], int] | None:
        """Initial (R, A) for ``segment_ids`` from the last run with the same settings, and how
        many segments they carried over; None when there is nothing usable."""
        path = self._path(asset, partition, settings)
        if not path.exists():
            return None
        with np.load(path, allow_pickle=False) as saved:
            if json.loads(str(saved["settings"])) != _jsonable(settings):
                return None
            old_ids = [str(i) for i in saved["segment_ids"]]
            R_old, A_old = saved["R"], saved["A"]
        position = {segment: index for index, segment in enumerate(old_ids)}
        new_index = [i for i, segment in enumerate(segment_ids) if segment in position]
        if not new_index:
            return None
        old_index = [position[segment_ids[i]] for i in new_index]
        n = len(segment_ids)
        R, A = np.zeros((n, n), R_old.dtype), np.zeros((n, n), A_old.dtype)
        R[np.ix_(new_index, new_index)] = R_old[np.ix_(old_index, old_index)]
        A[np.ix_(new_index, new_index)] = A_old[np.ix_(old_index, old_index)]
        return (R, A), len(new_index)

    def save(
        self,
        asset: str,
        partition: str,
        settings: dict,
        segment_ids: list[str],
        messages: tuple[np.ndarray, np.ndarray],
    ) -> None:
        path = self._path(asset, partition, settings)
        path.parent.mkdir(parents=True, exist_ok=True)
        temporary = path.with_suffix(".tmp.npz")
        np.savez(
            temporary,
            R=messages[0],
            A=messages[1],
            segment_ids=np.array(segment_ids),
            settings=json.dumps(_jsonable(settings)),
        )
        temporary.replace(path)  # never leave a half-written file behind


def _jsonable(settings: dict) -> dict:
    return json.loads(json.dumps(settings, sort_keys=True, default=str))

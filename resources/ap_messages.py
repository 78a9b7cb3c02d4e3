"""Where the ap_* assets keep AP's final messages (R, A) between materializations, so that the
next run on the same data set and settings starts from them (incremental AP) instead of zeros.

One ``.npz`` per asset, partition and AP/model settings (a hash of them names the file): R, A,
the segment ids they belong to, the settings, and the similarity matrix they were computed on.
A warm start must never change the answer, so messages are carried over only

- from a run that converged (a non-converged run deletes the saved messages: its last state
  depends on where it started, and so would the next run's answer);
- between segments whose similarities are bit for bit the same as then: the matrix is compared
  by content, so a change of the similarity's own settings (HMM samples, seed, ...) or of the
  data behind a segment means a cold start;
- for the same set of segments, unless ``partial`` is asked for (APConfig ``incremental``):
  starting from a converged run's messages for the same matrix gives that run's answer again,
  but messages carried over to a grown or shrunk set can lead elsewhere (NATOPS, 10 % of the
  segments added: 45 clusters instead of a cold run's 44, ARI 0.92 between the two).

With ``partial``, segments that stayed keep their messages; new ones start at 0; removed ones
are dropped (incremental AP).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import dagster as dg
import numpy as np
from pydantic import Field

from motion.ap.incremental import carry_messages
from resources.paths import storage_dir


class APMessageStore(dg.ConfigurableResource):
    """Keeps AP messages under ``base_dir`` (empty: ``<Dagster storage>/ap_messages``)."""

    base_dir: str = Field(default="", description="folder for the saved messages")

    def _path(self, asset: str, partition: str, settings: dict) -> Path:
        root = Path(self.base_dir) if self.base_dir else storage_dir() / "ap_messages"
        key = hashlib.sha1(json.dumps(_jsonable(settings)).encode()).hexdigest()[:16]
        return root / asset / partition / f"{key}.npz"

    def warm_start(
        self,
        asset: str,
        partition: str,
        settings: dict,
        segment_ids: list[str],
        similarity: np.ndarray,
        partial: bool = False,
    ) -> tuple[tuple[np.ndarray, np.ndarray], int] | None:
        """Initial (R, A) for ``segment_ids`` (n) from the last converged run with the same
        settings, and how many segments they carried over; None when there is nothing usable.

        ``similarity`` (n, n) is this run's matrix: a saved segment is carried over only if its
        similarities to every other carried-over segment are exactly those of the saved run.
        Without ``partial`` the saved and the current segments must be the same set.
        """
        path = self._path(asset, partition, settings)
        if not path.exists():
            return None
        with np.load(path, allow_pickle=False) as saved:
            if json.loads(str(saved["settings"])) != _jsonable(settings):
                return None
            old_ids = [str(i) for i in saved["segment_ids"]]
            R_old, A_old, S_old = saved["R"], saved["A"], saved["S"]
        if not partial and set(old_ids) != set(segment_ids):
            return None
        return carry_messages(old_ids, (R_old, A_old), S_old, segment_ids, similarity)

    def save(
        self,
        asset: str,
        partition: str,
        settings: dict,
        segment_ids: list[str],
        similarity: np.ndarray,
        messages: tuple[np.ndarray, np.ndarray],
        converged: bool,
    ) -> None:
        """Keep the messages of a converged run; forget any for these settings otherwise."""
        path = self._path(asset, partition, settings)
        if not converged:
            path.unlink(missing_ok=True)
            return
        path.parent.mkdir(parents=True, exist_ok=True)
        temporary = path.with_suffix(".tmp.npz")
        np.savez(
            temporary,
            R=messages[0],
            A=messages[1],
            S=np.asarray(similarity),
            segment_ids=np.array(segment_ids),
            settings=json.dumps(_jsonable(settings)),
        )
        temporary.replace(path)  # never leave a half-written file behind


def _jsonable(settings: dict) -> dict:
    return json.loads(json.dumps(settings, sort_keys=True, default=str))

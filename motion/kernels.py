"""Every compiled (numba) kernel of the library, compiled once into numba's on-disk cache.

The kernels (AP's message updates, dense and on candidate columns; the DMP's Euler loops; the
HMM forward algorithm; sktime's MiniRocket) carry numba's ``cache=True``: a compiled kernel is
kept beside its module (``__pycache__``) and later processes load it. But the first process
that calls a kernel compiles it, and in a fresh checkout every process started before the cache
exists compiles it again: the two first data-set processes of ``make run`` side by side, the
test workers and the processes they start. ``make install`` calls :func:`compile_kernels` once
instead. It runs the kernels' callers on a small data set (the committed ``blocks``, 24
segments; MiniRocket on a tiny panel), so that the kernels compile for the argument types the
pipeline passes them.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np


def compile_kernels(dataset_folder: Path | str) -> None:
    """Compile every kernel: fit the DMPs and HMMs of the data set in ``dataset_folder`` and
    their similarities (the DMP's Euler loop, the HMM forward algorithm), roll one DMP out (the
    generation's loop), run dense AP on both (float64 and float32 messages) and leveraged AP
    (the candidate-column kernels, float32 and float64) on the DMP features, and fit and apply
    MiniRocket on a tiny panel."""
    from motion.ap.engine import AffinityPropagationWarning, affinity_propagation
    from motion.ap.leveraged import leveraged_affinity_propagation
    from motion.data.segmentation import segment_dataset
    from motion.library.build import segmentation_for
    from motion.models import MODEL_BY_ID, fit_and_compare
    from motion.models.datasets import load_dataset
    from motion.models.dmp.primitive import rollout
    from motion.models.rocket import minirocket
    from motion.settings import SegmentationSettings

    dataset = load_dataset(Path(dataset_folder))
    segments = segment_dataset(dataset, segmentation_for(dataset) or SegmentationSettings())
    fitted = {}
    for model in ("dmp", "hmm"):
        fitted.update(fit_and_compare(MODEL_BY_ID[model], segments, dataset.defaults))
    rollout(fitted["dmp"][0][0])  # generation's Euler loop (fitting integrates another)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AffinityPropagationWarning)
        for _, similarity in fitted.values():
            for dtype in (np.float64, np.float32):  # the messages' type (float32 at size)
                affinity_propagation(similarity.matrix, dtype=dtype)
        features = np.asarray(fitted["dmp"][1].features, dtype=float)
        for dtype in (np.float32, np.float64):
            leveraged_affinity_propagation(
                features, n_candidates=max(2, len(features) // 2), n_rounds=2, dtype=dtype
            )
    minirocket.compile_kernels()

"""Building an exemplar library: from a clustering (:func:`build_library`, what the pipeline's
``motion_library_<model>`` assets call) or straight from a data set
(:func:`library_from_dataset`, without the pipeline)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

import numpy as np
import pandas as pd

from motion.ap import policy
from motion.data.capture import Dataset
from motion.data.segmentation import Segment, segment_dataset, settings_for
from motion.data.standardise import Standardiser
from motion.library.generation import exemplar_dmps
from motion.library.types import (
    LibraryEntry,
    LibraryError,
    LibrarySettings,
    MotionLibrary,
    distance_models,
)
from motion.models import MODEL_BY_ID, fit_and_compare
from motion.models.dmp.primitive import DMP
from motion.models.hmm.gaussian_hmm import HMM
from motion.models.hmm.record import own_hmm
from motion.settings import (
    APSettings,
    SegmentationSettings,
    Settings,
)
from motion.similarity.matrices import Similarity
from motion.similarity.memory import MemoryBudgetError


def build_library(
    dataset: str,
    segments: Sequence[Segment],
    labels: np.ndarray,
    exemplars: np.ndarray,
    settings: LibrarySettings,
    *,
    hmms: Sequence[HMM] | None = None,
    representations: dict[str, Sequence[np.ndarray]] | None = None,
    generation_dmps: Sequence[DMP] | None = None,
    provenance: dict | None = None,
) -> MotionLibrary:
    """The exemplar library of a clustering.

    Parameters
    ----------
    dataset : str
        The data set's name (the library's ``dataset``).
    segments : sequence of Segment, length n
        The clustered segments.
    labels : ndarray of int, shape (n,)
        The cluster of each segment, 0..K-1.
    exemplars : ndarray of int, shape (K,)
        The exemplar's segment index per cluster.
    settings : LibrarySettings
        How new data is treated; ``settings.standardiser`` None: fitted over ``segments``.
    hmms : sequence of HMM, length n, optional
        The segments' HMMs (the pipeline has them); fitted with ``settings`` where needed
        otherwise.
    representations : dict of str to sequence of ndarray, optional
        What the model's recognition would compute for each segment, by model id (e.g. ``dmp``:
        the clustering weights, each (C * n_basis,)); computed where not given.
    generation_dmps : sequence of DMP, length K, optional
        The exemplars' generation DMPs in cluster order
        (:func:`motion.library.generation.exemplar_dmps`, fitted with ``settings.generation_ridge``
        where not given).
    provenance : dict, optional
        Where the library came from (data set, Dagster run, ...), kept as it is.

    Returns
    -------
    MotionLibrary
        One entry per cluster. Each cluster's spread is measured with the library's own distance
        (recognition's), so the novelty thresholds are in its units.
    """
    labels, exemplars = np.asarray(labels), np.asarray(exemplars, dtype=int)
    if len(labels) != len(segments):
        raise LibraryError(f"{len(labels)} labels for {len(segments)} segments")
    if generation_dmps is None:
        generation_dmps = exemplar_dmps(
            segments,
            exemplars,
            settings.dmp.n_basis,
            settings.channels,
            settings.generation_ridge,
        )
    if len(generation_dmps) != len(exemplars):
        raise LibraryError(f"{len(generation_dmps)} generation DMPs for {len(exemplars)} exemplars")
    if settings.standardiser is None:
        settings = replace(settings, standardiser=Standardiser.fit([s.values for s in segments]))
    # what is already known of each segment, by model id (its own HMM); filled in as needed
    known = [{} for _ in segments]
    if hmms is not None:
        for entry, hmm in zip(known, hmms, strict=True):
            entry["hmm"] = hmm
    for model_id, values in (representations or {}).items():
        for entry, value in zip(known, values, strict=True):
            entry[model_id] = np.asarray(value, dtype=float)
    models = distance_models(settings.model)
    members_of = [np.flatnonzero(labels == cluster) for cluster in range(len(exemplars))]
    true = [s.label for s in segments]
    entries = []
    for cluster, exemplar in enumerate(exemplars):
        segment = segments[int(exemplar)]
        hmm = known[int(exemplar)].get("hmm") or own_hmm(settings, segment.values)
        known[int(exemplar)]["hmm"] = hmm
        stored = {}
        for model in models:
            value = known[int(exemplar)].get(model.id)
            if value is None or isinstance(value, HMM):
                value = model.recognition.represent(settings, segment)
            if value is not None:
                stored[model.id] = np.asarray(value, dtype=float)
        member_labels = [true[m] for m in members_of[cluster] if true[m] is not None]
        entries.append(
            LibraryEntry(
                cluster=cluster,
                exemplar=segment.segment_id,
                members=tuple(segments[m].segment_id for m in members_of[cluster]),
                representations=stored,
                dmp=generation_dmps[cluster],
                hmm=hmm,
                spread=np.zeros(len(members_of[cluster])),
                threshold=np.inf,
                label=pd.Series(member_labels).mode().iloc[0] if member_labels else None,
            )
        )
    library = MotionLibrary(dataset, settings, tuple(entries), dict(provenance or {}))
    model = MODEL_BY_ID[settings.model]
    if model.recognition.prepare is not None:
        library = replace(library, settings=model.recognition.prepare(library, segments, known))
    spreads = [
        np.array(
            [
                model.recognition.distances(library, segments[m], known[m])[cluster]
                for m in members_of[cluster]
            ]
        )
        for cluster in range(len(exemplars))
    ]
    thresholds = novelty_thresholds(spreads, settings.novelty_factor)
    entries = tuple(
        replace(entry, spread=spread, threshold=threshold)
        for entry, spread, threshold in zip(library.entries, spreads, thresholds, strict=True)
    )
    return replace(library, entries=entries)


def novelty_thresholds(spreads: Sequence[np.ndarray], factor: float) -> list[float]:
    """The novelty threshold of each cluster: ``factor`` x its reach.

    Parameters
    ----------
    spreads : sequence of ndarray, length K
        Per cluster, each member's distance to the exemplar (the exemplar's own 0 among them).
    factor : float
        The novelty factor (``motion.settings.NOVELTY_FACTOR`` by default).

    Returns
    -------
    list of float, length K
        ``factor`` x reach, the reach the largest member distance (0 for a cluster of identical
        members: anything that differs from them is novel); for a cluster without other
        members the median reach of those that have a positive one. When no cluster has that
        there is no spread to learn from: infinity (nothing is novel).
    """
    reaches = [float(np.max(s)) if len(s) > 1 else None for s in spreads]
    known = [r for r in reaches if r is not None and r > 0]
    fallback = float(np.median(known)) if known else np.inf
    return [factor * (r if r is not None else fallback) for r in reaches]


def segmentation_for(dataset: Dataset) -> SegmentationSettings | None:
    """The segmentation settings of a data set.

    Parameters
    ----------
    dataset : Dataset
        A loaded data set.

    Returns
    -------
    SegmentationSettings or None
        Its ``dataset.toml`` defaults; None when it is pre-segmented.
    """
    return None if dataset.presegmented else settings_for(dataset)


def library_settings(
    model: str,
    channels: Sequence[str],
    segmentation: SegmentationSettings | None,
    defaults: dict,
    *,
    segments: Sequence[Segment],
    fps: float | None = None,
    given: dict[str, Settings] | None = None,
    fitted_transforms: dict | None = None,
    **options,
) -> LibrarySettings:
    """The settings of a ``model`` library, from a data set's defaults and fitted segments.

    Parameters
    ----------
    model : str
        The library's model id (a key of :data:`motion.models.MODEL_BY_ID`).
    channels : sequence of str, length C
        The channel names.
    segmentation : SegmentationSettings or None
        How new recordings are segmented (None: each recording is one motion).
    defaults : dict
        The data set's ``dataset.toml`` ``[defaults]`` table.
    segments : sequence of Segment
        The training segments: the standardiser and the models' library transforms are fitted
        over them.
    fps : float, optional
        The training recordings' frame rate (None: they had times).
    given : dict of str to Settings, optional
        Fit settings by model id that win over ``defaults`` (the pipeline's, as they shaped the
        similarity).
    fitted_transforms : dict, optional
        Library transforms by model id already fitted on ``segments`` with the same settings
        and standardiser (the pipeline's ``<id>_models``, see
        :attr:`motion.models.LibraryTransform.of_models`): taken instead of fitting again.
    **options
        Other :class:`LibrarySettings` fields (``generation_ridge``, ``novelty_factor``).

    Returns
    -------
    LibrarySettings
        The fit settings of every model the library's distance uses, the DMP features' and the
        HMMs' settings (every library stores exemplar DMPs and HMMs), the standardiser and the
        transforms.
    """
    given = dict(given or {})
    chosen = {
        m.id: given.get(m.id) or m.fit_settings.resolve(defaults, m.id)
        for m in {*distance_models(model), MODEL_BY_ID["dmp"], MODEL_BY_ID["hmm"]}
    }
    dmp, hmm = chosen.pop("dmp"), chosen.pop("hmm")
    standardiser = Standardiser.fit([s.values for s in segments])
    fitted_transforms = fitted_transforms or {}
    transforms = {
        m.id: fitted_transforms[m.id]
        if m.id in fitted_transforms
        else m.library_transform.fit(segments, chosen[m.id], standardiser)
        for m in distance_models(model)
        if m.library_transform is not None
    }
    return LibrarySettings(
        model=model,
        channels=tuple(channels),
        segmentation=segmentation,
        dmp=dmp,
        hmm=hmm,
        standardiser=standardiser,
        fps=fps,
        model_settings=chosen,
        transforms=transforms,
        **options,
    )


def _fitted(dataset: Dataset, model: str):
    """A data set's segments and ``model`` (with the models it uses) fitted on them:
    (segments, :func:`motion.models.fit_and_compare`'s result)."""
    segments = segment_dataset(dataset, segmentation_for(dataset) or SegmentationSettings())
    return segments, fit_and_compare(
        MODEL_BY_ID[model], segments, dataset.defaults, dataset.channels
    )


def dataset_levels(dataset: Dataset, model: str = "dmp"):
    """The stable levels of a data set's ``model`` similarity (:func:`motion.ap.label_free.levels`
    of its preference sweep, with the ARI where the data set has labels), widest first, and the
    number of segments."""
    from motion.ap.label_free import levels
    from motion.ap.sweep import LABEL_FREE_POINTS, sweep_preferences
    from motion.data.segmentation import true_labels

    segments, fitted = _fitted(dataset, model)
    ap = APSettings.resolve(dataset.defaults, model)
    S = fitted[model][1].matrix
    sweep = sweep_preferences(S, LABEL_FREE_POINTS, true_labels(segments), **ap.options())
    return levels(sweep), len(segments)


def library_from_dataset(
    dataset: Dataset,
    model: str = "dmp",
    *,
    recording_ids: Sequence[str] | None = None,
    preference: str | float | None = None,
    clusters: int | None = None,
) -> MotionLibrary:
    """Cluster a data set as the pipeline's ``ap_<model>`` does and build its library.

    For experiments and robots without Dagster; the pipeline's ``motion_library_<model>`` assets
    build theirs from the stored assets instead (same steps, any config).

    Parameters
    ----------
    dataset : Dataset
        A loaded data set (:func:`motion.models.datasets.load_dataset`); every setting from its
        ``dataset.toml``, else the library's defaults.
    model : str, default "dmp"
        The motion model whose similarity is clustered.
    recording_ids : sequence of str, optional
        Only these recordings.
    preference : str or float, optional
        AP's preference (a mode such as "median" or a number); default the model's.
    clusters : int, optional
        Instead of a preference, a level: AP where it gives this many clusters (the middle of
        the preference sweep's widest run of that count, :func:`motion.ap.label_free.levels`;
        where the sweep never gives it, the preference that does, found by bisection).

    Returns
    -------
    MotionLibrary
        One entry per AP cluster.
    """
    if recording_ids is not None:
        keep = set(recording_ids)
        dataset = replace(
            dataset, recordings=tuple(r for r in dataset.recordings if r.recording_id in keep)
        )
    segmentation = segmentation_for(dataset)
    segments, fitted = _fitted(dataset, model)
    settings = library_settings(
        model, dataset.channels, segmentation, dataset.defaults, segments=segments, fps=dataset.fps
    )
    similarity = Similarity(
        model, fitted[model][1].matrix, segments, fitted[model][1].features, dataset.channels
    )
    ap = APSettings.resolve(dataset.defaults, model, preference=preference)
    if clusters is not None:
        if preference is not None:
            raise LibraryError("give a preference or a number of clusters, not both")
        if not 1 <= clusters <= len(similarity):
            raise LibraryError(
                f"--clusters {clusters}: the data set has {len(similarity)} segments"
            )
    try:  # the pipeline's ap_<model> policy: dense or leveraged, the size rules, the fallback
        outcome = policy.cluster(similarity, ap, step=f"ap_{model}", level=clusters or 0)
    except (policy.APPolicyError, MemoryBudgetError) as error:
        raise LibraryError(str(error)) from None
    result = outcome.result
    hmms = fitted["hmm"][0] if "hmm" in fitted else None
    return build_library(
        dataset.name,
        segments,
        result.labels,
        result.exemplars,
        settings,
        hmms=hmms,
        provenance={
            "built_by": "motion.library.library_from_dataset",
            "ap_converged": result.converged,
            "ap_engine": outcome.engine,
        },
    )

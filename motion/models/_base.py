"""The types every motion model module shares (the registry, :mod:`motion.models`, lists the
models; this module knows none of them, so that a model module imports it without importing the
registry back)."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from motion.data.segmentation import Segment
from motion.settings import BRANCH_SETTINGS, KMeansSettings, NoSettings, Settings

Progress = Callable[[str], None] | None


@dataclass(frozen=True)
class Similarities:
    """What a model's ``similarity`` returns: S (n, n), larger = more alike, diagonal 0;
    ``features`` (n, d) the Euclidean vectors behind S where the model has them (Ward and
    K-means use them), else None; ``unscaled_distances`` (n, n) the distances before a scaling
    the model applies (kept so that experiments compare scalings without recomputing), else
    None."""

    matrix: np.ndarray
    features: np.ndarray | None = None
    unscaled_distances: np.ndarray | None = None


@dataclass(frozen=True)
class ExperimentVariant:
    """One row group of a model's experiments: the similarity ``matrix`` (n, n) (and
    ``features``) of a variant of the model, ``name`` its MLflow ``features`` tag and report
    row, ``params`` the settings that make it a variant (e.g. ``n_basis``), ``seconds`` what
    computing it took."""

    name: str
    matrix: np.ndarray
    features: np.ndarray | None = None
    params: dict = field(default_factory=dict)
    seconds: float = 0.0


@dataclass(frozen=True)
class Recognition:
    """How an exemplar library of this model measures distances.

    ``represent(library_settings, segment)`` -> the array an entry stores for its exemplar
    (None: the model needs nothing beyond the exemplar's HMM and DMP every entry holds);
    ``distances(library, segment, known)`` -> (K,) the distance of ``segment`` to each entry's
    exemplar, ``known`` a dict of what is already computed for this segment by model id (e.g.
    its own HMM), filled in as it goes, so that a fused library computes each part once;
    ``prepare(library, segments, known)`` -> the library's settings completed from the
    training segments (``known`` one dict per segment), before the spreads are measured;
    ``shape(library_settings)`` -> the shape of the array ``represent`` gives (what a library
    file's check holds an entry's stored array to; None: the model stores none).
    """

    represent: Callable[[Any, Segment], np.ndarray | None]
    distances: Callable[[Any, Segment, dict], np.ndarray]
    prepare: Callable[[Any, Sequence[Segment], Sequence[dict]], Any] | None = None
    shape: Callable[[Any], tuple[int, ...]] | None = None


def euclidean_recognition(
    model_id: str,
    represent: Callable[[Any, Segment], np.ndarray],
    shape: Callable[[Any], tuple[int, ...]] | None = None,
) -> Recognition:
    """The recognition of a model whose library compares feature vectors: each entry stores
    ``represent(settings, exemplar)`` (of ``shape(settings)``) under ``model_id``, and a new
    segment's distance to it is the Euclidean distance between the vectors."""

    def distances(library, segment: Segment, known: dict) -> np.ndarray:
        if model_id not in known:
            known[model_id] = represent(library.settings, segment)
        exemplars = np.stack([e.representations[model_id] for e in library.entries])
        return np.linalg.norm(exemplars - known[model_id], axis=1)

    return Recognition(represent, distances, shape=shape)


@dataclass(frozen=True)
class LibraryTransform:
    """A transform fitted on a data set that a library of the model must keep to treat new
    segments the same way (e.g. the rocket model's kernels, scaler and PCA):
    ``fit(segments, fit_settings, standardiser)`` -> the transform (an object with
    ``to_dict()``, plain numbers for the library file), ``load(dict)`` -> the transform again
    (ValueError when the dict cannot be one); ``of_models(models)`` -> the transform the
    model's fitted models (``<id>_models``) already hold, fitted as ``fit`` would fit it (the
    library takes it instead of fitting again), or None; ``check(transform, library_settings)``
    -> ValueError when a loaded transform does not fit the library's other settings (its
    channels, the frames the model resamples to), before any compiled kernel sees it."""

    fit: Callable[[Sequence[Segment], Any, Any], Any]
    load: Callable[[dict], Any]
    of_models: Callable[[Any], Any] | None = None
    check: Callable[[Any, Any], None] | None = None


@dataclass(frozen=True)
class MotionModel:
    """A motion model. ``fit(segments, settings, channels, progress, upstream)`` -> its models
    (one per segment, or one object for the data set), ``settings`` a ``fit_settings``
    instance and ``upstream`` {model id: Similarity} of the models in ``uses``;
    ``similarity(models, segments, settings, progress)`` -> :class:`Similarities`, ``settings``
    a ``similarity_settings`` instance.

    ``has_features``: whether it gives Euclidean feature vectors (Ward and K-means apply only
    then); ``features_tag`` the MLflow ``features`` tag of its clusterings; ``library_uses`` the
    models whose fitted models (``<id>_models``) the library reuses instead of fitting again;
    ``describe_fit(models, segments)`` metadata of the models asset; ``fit_warnings(models,
    segments)`` {segment id: what went wrong} for the asset check and the report;
    ``variants(segments, similarity, models, defaults, progress)`` the experiment variants
    beside the configured one (a list of :class:`ExperimentVariant`), ``variant_name(fit,
    compare)`` the configured one's name from its fit and similarity settings where it is not
    ``features_tag``; ``distributes``: its ``similarity`` also takes ``runner=`` (a
    :class:`motion.similarity.parallel.BlockRunner`), which the pipeline points at a Dask cluster
    when one is configured, for distances too costly for one machine; ``candidate_pairs(models,
    segments, settings, progress)`` (and ``runner=`` where it distributes) -> a
    :class:`motion.similarity.candidate_pairs.CandidatePairs`, the same similarity computed only for
    the pairs asked for (the path at sizes where every pair is too many; None: the model has only
    the dense similarity); ``candidate_pairs_above``: above this many segments the similarity's
    ``pairs`` "auto" takes candidate pairs even where the dense one fits the memory budget (the
    size where they became the faster path, measured; None: on the budget alone);
    ``library_transform`` a :class:`LibraryTransform` when the
    model's recognition needs one fitted on the training segments (None: it needs only the
    library's standardiser and settings); ``min_frames`` the fewest frames its fit takes (a
    recording with fewer is refused by the capture check, which names the model)."""

    id: str
    description: str
    fit_settings: type[Settings]
    fit: Callable[..., Any]
    similarity_settings: type[Settings]
    similarity: Callable[..., Similarities]
    has_features: bool
    features_tag: str
    recognition: Recognition
    uses: tuple[str, ...] = ()
    library_uses: tuple[str, ...] = ()
    describe_fit: Callable[[Any, Sequence[Segment]], dict] = lambda models, segments: {}
    fit_warnings: Callable[[Any, Sequence[Segment]], dict[str, str]] | None = None
    variants: Callable[..., list[ExperimentVariant]] | None = None
    variant_name: Callable[[Settings, Settings], str] | None = None
    distributes: bool = False
    candidate_pairs: Callable[..., Any] | None = None
    candidate_pairs_above: int | None = None
    library_transform: LibraryTransform | None = None
    min_frames: int = 2  # the fewest frames a segment's fit takes (the capture check names it)

    def configured_variant(self, fit: Settings, compare: Settings) -> str:
        """The experiment rows' ``features`` name of the configured similarity (``fit``,
        ``compare``: the settings behind it): ``variant_name``'s, else ``features_tag``."""
        return self.variant_name(fit, compare) if self.variant_name else self.features_tag

    @property
    def settings_classes(self) -> tuple[type[Settings], ...]:
        """Every settings class of this model's branch (its ``[defaults.<id>]`` table)."""
        classes = [self.fit_settings, self.similarity_settings]
        if self.has_features:
            classes.append(KMeansSettings)
        classes += list(BRANCH_SETTINGS)
        return tuple(c for c in dict.fromkeys(classes) if c is not NoSettings)

    def resolve(self, defaults: Mapping) -> tuple[Settings, Settings]:
        """The fit and similarity settings from a data set's ``[defaults]`` table."""
        return (
            self.fit_settings.resolve(defaults, self.id),
            self.similarity_settings.resolve(defaults, self.id),
        )

"""The exemplar library: one entry per motion group, enough to regenerate the group's motion
and to recognise new recordings, in a portable file.

An entry holds the cluster's exemplar (its segment id, its DMP for generation, its clustering
feature vector, its Gaussian HMM), the member ids and the cluster's spread: the distance of
each member to the exemplar. The library also keeps every setting needed to treat new data
the same way (segmentation, DMP basis and ridge, the HMM settings and the per-channel
standardisation of the HMMs).

**Distance** (the library's ``model`` decides which): each model of the registry
(:mod:`motion.models`) says how its library measures the distance of a new segment to an
exemplar (its ``recognition``): ``dmp`` the paper's Euclidean distance between clustering DMP
weight vectors (the channel's units); ``hmm`` the symmetrised eq. (4) in nats per frame (see
:mod:`motion.models.hmm.record`); ``trajectory`` and ``dtw`` the Euclidean and the DTW distance
between standardised trajectories; ``fused`` the mean of those, each normalised by its distribution
over the training segments. What a model needs of an exemplar is stored in the entry's
``representations`` under the model's id.

**Novelty**: a segment is ``novel`` when its distance to the nearest exemplar exceeds that
cluster's ``threshold = NOVELTY_FACTOR x reach``, ``reach`` the largest distance of a member to
its exemplar (for a cluster of one segment: the median reach of the other clusters). Recognition
computes distances exactly as the spread was computed, so the threshold is in the same units.

**File format** (``FORMAT``, version ``FORMAT_VERSION``): one UTF-8 JSON object, arrays as
nested lists of numbers (floats round-trip exactly), no pickles; documented field by field in
:func:`to_json_dict`. A file of another format version is refused with a clear message.

The package, one concept a module: :mod:`~motion.library.types` (the entry, the settings, the
library), :mod:`~motion.library.build` (from a clustering or a data set),
:mod:`~motion.library.recognition` and :mod:`~motion.library.file_format`. Everything is
imported from ``motion.library``.
"""

from motion.library.build import (
    build_library,
    library_from_dataset,
    library_settings,
    novelty_thresholds,
    segmentation_for,
)
from motion.library.file_format import (
    FORMAT,
    FORMAT_VERSION,
    check_library,
    from_json_dict,
    load_library,
    save_library,
    to_json_dict,
)
from motion.library.recognition import (
    RECOGNITION_COLUMNS,
    RecognitionWarning,
    at_library_rate,
    check_recording,
    in_library_order,
    recognize,
    recognize_segment,
    recordings_from_frames,
    unable_to_recognise,
)
from motion.library.types import (
    EXEMPLAR_MODELS,
    LibraryEntry,
    LibraryError,
    LibrarySettings,
    MotionLibrary,
    distance_models,
)

__all__ = [
    "FORMAT",
    "FORMAT_VERSION",
    "EXEMPLAR_MODELS",
    "LibraryEntry",
    "LibraryError",
    "LibrarySettings",
    "MotionLibrary",
    "RECOGNITION_COLUMNS",
    "RecognitionWarning",
    "at_library_rate",
    "build_library",
    "check_library",
    "check_recording",
    "distance_models",
    "from_json_dict",
    "in_library_order",
    "library_from_dataset",
    "library_settings",
    "load_library",
    "novelty_thresholds",
    "recognize",
    "recognize_segment",
    "recordings_from_frames",
    "save_library",
    "segmentation_for",
    "to_json_dict",
    "unable_to_recognise",
]

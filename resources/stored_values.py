"""Where asset values are kept between runs: pickles under one folder, one file per asset and
partition (the layout of Dagster's filesystem IO manager, on its public ``UPathIOManager``), with
a clear answer when a stored value cannot be read back.

Big arrays (a similarity matrix is 8 n² bytes: 46 MB at 2,400 segments, 800 MB at 10,000) are
kept out of the pickle, in ``<file>.arrays-<token>`` beside it (pickle protocol 5's
out-of-band buffers), and memory-mapped when read: a reader pages in only the parts it touches, and
several steps reading one matrix at once share the page cache instead of holding a copy each.
The arrays come back as they were stored (float64 stays float64, so no result changes) and
writable (copy on write: a reader's changes never reach the file). Files of the older
all-in-one layout still read.

A value pickled by an older version of the pipeline may name a class or module that no longer
exists, and a file being written by another process at that moment is cut short. Read as one
of many partitions (``results_report`` reads every data set's ``results``), such a value becomes
an :class:`UnreadableValue` that the reader leaves out and names, instead of failing the step
and so the report of every other data set; read alone, it is a :class:`StoredValueError` that
says which file and what to rematerialize. A value pickled before motion/ was laid out in rooms
(issue 51) names its classes by their old modules: :data:`MOVED_MODULES` reads them where they
are now.
"""

import mmap
import os
import pickle
import uuid
from dataclasses import dataclass

import dagster as dg
from upath import UPath

from motion.models import MODEL_IDS
from resources.model_choice import environment_models

# A run with this tag "true" keeps no asset value in memory once it is stored (see
# ``_Pickles.handle_output``): run_all's in-process runs, whose tables read the store
STORED_ONLY_TAG = "motion/stored_only"

# what unpickling a value of another version, or a file cut short, raises
UNREADABLE = (ImportError, AttributeError, EOFError, pickle.UnpicklingError, TypeError)


# motion/'s modules before the rooms (issue 51) -> where they are now, for values stored before
MOVED_MODULES = {
    "motion._ap_kernels": "motion.ap._kernels",
    "motion._dmp_kernels": "motion.models.dmp._kernels",
    "motion._hmm_kernels": "motion.models.hmm._kernels",
    "motion.affinity": "motion.ap.engine",
    "motion.algorithms": "motion.baselines.registry",
    "motion.ap_for_k": "motion.ap.target_k",
    "motion.baselines": "motion.baselines.clusterers",
    "motion.blocks": "motion.data.blocks",
    "motion.candidate_pairs": "motion.similarity.candidate_pairs",
    "motion.capture": "motion.data.capture",
    "motion.cli": "motion.library.cli",
    "motion.datasets": "motion.models.datasets",
    "motion.dmp": "motion.models.dmp.primitive",
    "motion.dmp_features": "motion.models.dmp.features",
    "motion.dtw": "motion.models.dtw.distance",
    "motion.estimator": "motion.ap.estimator",
    "motion.evaluation": "motion.data.metrics",
    "motion.experiments": "motion.research.experiments",
    "motion.generation": "motion.library.generation",
    "motion.hmm": "motion.models.hmm.gaussian_hmm",
    "motion.hmm_distance": "motion.models.hmm.distance",
    "motion.label_free": "motion.ap.label_free",
    "motion.leveraged_ap": "motion.ap.leveraged",
    "motion.leveraged_plan": "motion.ap.leveraged_plan",
    "motion.memory": "motion.similarity.memory",
    "motion.models.dmp": "motion.models.dmp.record",
    "motion.models.dtw": "motion.models.dtw.record",
    "motion.models.hmm": "motion.models.hmm.record",
    "motion.models.rocket": "motion.models.rocket.record",
    "motion.models.trajectory": "motion.models.trajectory.record",
    "motion.parallel": "motion.similarity.parallel",
    "motion.preference": "motion.similarity.pair_preference",
    "motion.robustness": "motion.research.robustness",
    "motion.rocket": "motion.models.rocket.minirocket",
    "motion.segment_map": "motion.research.segment_map",
    "motion.segmentation": "motion.data.segmentation",
    "motion.serving": "motion.library.serving",
    "motion.similarity": "motion.similarity.matrices",
    "motion.sweep": "motion.ap.sweep",
    "motion.trajectory": "motion.data.standardise",
}


class _Unpickler(pickle.Unpickler):
    """:class:`pickle.Unpickler` that finds a class of a moved module (:data:`MOVED_MODULES`)
    in its new module."""

    def find_class(self, module, name):
        return super().find_class(MOVED_MODULES.get(module, module), name)


def _unpickle(file, buffers=()):
    return _Unpickler(file, buffers=buffers).load()


class StoredValueError(Exception):
    """A stored asset value that this version of the pipeline cannot read."""


@dataclass(frozen=True)
class UnreadableValue:
    """Stands in for one partition's stored value that could not be read: ``path`` the file,
    ``problem`` why (the unpickling error)."""

    path: str
    problem: str


OUT_OF_BAND_BYTES = 1 << 20  # arrays from 1 MiB on go to <file>.arrays-<token>
_LAYOUT = "motion-stored-values/2"  # first object of a file whose big arrays lie beside it
# the header of a file also naming the Dagster run that wrote it: (layout, arrays, spans, run)
_LAYOUT_WITH_WRITER = "motion-stored-values/3"
_ALIGN = 64  # each array's offset in the arrays file, so that every dtype reads aligned


def arrays_path(path) -> UPath | None:
    """The file holding the big arrays of the stored value at ``path`` (None: it has none, or
    is of the older layout)."""
    with UPath(path).open("rb") as file:
        first = pickle.load(file)
    if _is_header(first) and first[1]:
        return UPath(path).parent / first[1]
    return None


def _is_header(first) -> bool:
    return isinstance(first, tuple) and (
        (len(first) == 3 and first[0] == _LAYOUT)
        or (len(first) == 4 and first[0] == _LAYOUT_WITH_WRITER)
    )


def stored_writer(path) -> str | None:
    """The Dagster run id that wrote the value at ``path`` (None: a file of an older layout,
    or written outside a run)."""
    with UPath(path).open("rb") as file:
        first = pickle.load(file)
    return first[3] if _is_header(first) and len(first) == 4 else None


def dump_value(obj, path: UPath, writer: str | None = None) -> None:
    """Pickle ``obj`` to ``path``, its arrays of :data:`OUT_OF_BAND_BYTES` or more to a file
    of their own beside it, named per write (``<file>.arrays-<token>``), so that a reader of
    the previous value never reads this one's arrays by the previous offsets. Order: the
    arrays, then the value file (written aside and renamed into place), then the previous
    arrays file is removed. ``writer``: the Dagster run id, kept in the file's header."""
    big: list[pickle.PickleBuffer] = []

    def keep_in_band(buffer: pickle.PickleBuffer) -> bool:
        if buffer.raw().nbytes < OUT_OF_BAND_BYTES:
            return True
        big.append(buffer)
        return False

    body = pickle.dumps(obj, protocol=5, buffer_callback=keep_in_band)
    token = uuid.uuid4().hex[:12]
    sidecar = UPath(f"{path}.arrays-{token}") if big else None
    staged = UPath(f"{path}.partial-{token}")
    spans = []
    try:
        if sidecar is not None:
            with sidecar.open("wb") as file:
                for buffer in big:
                    file.write(b"\0" * (-file.tell() % _ALIGN))
                    spans.append((file.tell(), buffer.raw().nbytes))
                    file.write(buffer.raw())
        with staged.open("wb") as file:
            name = sidecar.name if sidecar else None
            pickle.dump((_LAYOUT_WITH_WRITER, name, spans, writer), file, 5)
            file.write(body)
        staged.replace(path)
    except BaseException:  # e.g. a full disk: the previous value stays, nothing half is left
        staged.unlink(missing_ok=True)
        if sidecar is not None:
            sidecar.unlink(missing_ok=True)
        raise
    for stale in path.parent.glob(f"{path.name}.arrays-*"):
        if sidecar is None or stale.name != sidecar.name:
            stale.unlink(missing_ok=True)


def load_value(path: UPath):
    """The value :func:`dump_value` stored at ``path`` (or one of the older one-pickle
    layout), its big arrays memory-mapped copy-on-write."""
    with path.open("rb") as file:
        first = _unpickle(file)
        if not _is_header(first):
            return first  # the older layout: the value itself
        name, spans = first[1], first[2]
        buffers = []
        if spans:
            sidecar = path.parent / name
            try:
                with open(os.fspath(sidecar), "rb") as arrays:
                    size = os.fstat(arrays.fileno()).st_size
                    start, length = spans[-1]
                    if size < start + length:
                        raise EOFError(f"{sidecar}: cut short ({size} of {start + length} bytes)")
                    mapped = mmap.mmap(arrays.fileno(), 0, access=mmap.ACCESS_COPY)
            except FileNotFoundError:
                raise EOFError(f"{sidecar}: the file of its arrays is missing") from None
            view = memoryview(mapped)
            buffers = [view[start : start + length] for start, length in spans]
        return _unpickle(file, buffers=buffers)


# The metadata key of an input (dg.AssetIn(metadata={MODEL_INPUT: model id})) that belongs to
# one motion model's branch, in an asset that compares models: when the run materializes some
# models only, the others' inputs load as None (not last week's values beside today's).
MODEL_INPUT = "motion/model"


# The metadata key of an input (dg.AssetIn(metadata={OPTIONAL_INPUT: True})) that a step reads
# when it is stored and does without when it is not (never materialized for that data set): the
# input loads as None then.
OPTIONAL_INPUT = "motion/optional"


def models_in_run(run) -> frozenset[str] | None:
    """The motion models whose assets ``run`` (a DagsterRun) materializes: those of its asset
    selection, else those of ``$MOTION_MODELS`` (the job's own selection); None for every
    model (a selection of no model's asset, e.g. the report alone, reads every model's stored
    values)."""
    if not run.asset_selection:  # the job's own selection (an in-process materialize: empty)
        models = environment_models()
        return None if models == MODEL_IDS else frozenset(models)
    names = {key.to_user_string() for key in run.asset_selection}
    found = frozenset(
        model
        for model in MODEL_IDS
        if any(name.endswith(f"_{model}") or name.startswith(f"{model}_") for name in names)
    )
    return found or None


class _Pickles(dg.UPathIOManager):
    extension = ""  # as Dagster's FilesystemIOManager names its files

    def __init__(self, base_dir: str):
        super().__init__(base_path=UPath(base_dir))

    def load_input(self, context: dg.InputContext):
        model = (context.definition_metadata or {}).get(MODEL_INPUT)
        if model is not None:
            try:
                chosen = models_in_run(context.step_context.dagster_run)
            except (dg.DagsterInvariantViolationError, AttributeError):
                chosen = None  # outside a step: every model
            if chosen is not None and model not in chosen:
                return None
        if (context.definition_metadata or {}).get(OPTIONAL_INPUT):
            try:
                return super().load_input(context)
            except FileNotFoundError:
                return None
        return super().load_input(context)

    def handle_output(self, context: dg.OutputContext, obj) -> None:
        super().handle_output(context, obj)
        release_captured_output(context)

    def dump_to_path(self, context: dg.OutputContext, obj, path: UPath):
        dump_value(obj, path, context.run_id)

    def load_from_path(self, context: dg.InputContext, path: UPath):
        check_same_run(context, path)
        try:
            return load_value(path)
        except UNREADABLE as error:
            problem = f"{type(error).__name__}: {error}"
            if context.has_asset_partitions and len(context.asset_partition_keys) > 1:
                return UnreadableValue(str(path), problem)
            raise StoredValueError(
                f"{path}: the stored value of {context.asset_key.to_user_string()} cannot be "
                f"read ({problem}); it was written by another version of the pipeline or cut "
                "short. Materialize that asset again (the Dagster UI's Materialize, or make run)."
            ) from error


def release_captured_output(context: dg.OutputContext) -> None:
    """In a run tagged STORED_ONLY_TAG, let go of the value Dagster's ``execute_in_process``
    keeps of this output for the run's result (its output capture, held until the run ends):
    stored, it is read back from the store. Without this a run of every asset held every
    similarity matrix it made until its end (10,008 segments: 7 GB of arrays that no step
    read any more, measured by benchmarks/scale.py's per-step resident set). The capture is
    the step context's ``output_capture``, outside Dagster's documented API (dagster is pinned
    in requirements.lock); if it went, tests/pipelines/test_stored_values.py would fail."""
    try:
        run = context.step_context.dagster_run
        capture = context.step_context.output_capture
    except (dg.DagsterInvariantViolationError, AttributeError):
        return  # outside a step (a test's build_output_context): nothing is captured
    if capture is None or run.tags.get(STORED_ONLY_TAG) != "true":
        return
    for handle in [h for h in capture if h.step_key == context.step_key]:
        if handle.output_name == context.name:
            del capture[handle]


def check_same_run(context: dg.InputContext, path: UPath) -> None:
    """Fail, in one line, a step whose input this run materialized but another run has
    written since (two runs of one data set at once): the step would otherwise build on the
    other run's value, silently (a library from another run's clustering). An input this run
    did not materialize (a selection, a re-execution) may come from any earlier run."""
    try:  # outside a step (a test's build_input_context) there is no run to compare with
        run = context.step_context.dagster_run
        upstream_step = context.upstream_output.step_key
    except (dg.DagsterInvariantViolationError, AttributeError):
        return
    this_run = run.run_id
    # whether the upstream asset is one this run materializes (then before this step: it is
    # upstream): the run's steps, as every executor's step process sees them; a read of several
    # partitions (the report's) may take the others from any run
    if run.step_keys_to_execute is not None:
        selected = upstream_step in run.step_keys_to_execute
    else:
        selected = not run.asset_selection or context.asset_key in run.asset_selection
    several = context.has_asset_partitions and len(context.asset_partition_keys) != 1
    if not selected or several:
        return
    try:
        writer = stored_writer(path)
    except (OSError, *UNREADABLE):
        return  # the load reports what is wrong with the file
    if writer is not None and writer != this_run:
        partition = f" of {context.asset_partition_key}" if context.has_asset_partitions else ""
        raise dg.Failure(
            description=f"{context.asset_key.to_user_string()}{partition} was written by run "
            f"{writer} after this run ({this_run}) wrote it: another run of the same data set "
            "is going; this step stops rather than build on its values. Materialize again when "
            "that run has finished."
        )


class StoredValues(dg.ConfigurableIOManagerFactory):
    """Pickled asset values under ``base_dir`` (one file per asset and partition), as Dagster's
    ``FilesystemIOManager`` keeps them, read back as described in the module docstring."""

    base_dir: str

    def create_io_manager(self, context) -> _Pickles:
        return _Pickles(base_dir=self.base_dir)

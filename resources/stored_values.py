"""Where asset values are kept between runs: pickles under one folder, one file per asset and
partition (the layout of Dagster's filesystem IO manager, on its public ``UPathIOManager``), with
a clear answer when a stored value cannot be read back.

A value pickled by an older version of the pipeline may name a class or module that no longer
exists, and a file being written by another process at that moment is cut short. Read as one
of many partitions (``results_report`` reads every data set's ``results``), such a value becomes
an :class:`UnreadableValue` that the reader leaves out and names, instead of failing the step
and so the report of every other data set; read alone, it is a :class:`StoredValueError` that
says which file and what to rematerialize.
"""

import pickle
from dataclasses import dataclass

import dagster as dg
from upath import UPath

# what unpickling a value of another version, or a file cut short, raises
UNREADABLE = (ImportError, AttributeError, EOFError, pickle.UnpicklingError, TypeError)


class StoredValueError(Exception):
    """A stored asset value that this version of the pipeline cannot read."""


@dataclass(frozen=True)
class UnreadableValue:
    """Stands in for one partition's stored value that could not be read: ``path`` the file,
    ``problem`` why (the unpickling error)."""

    path: str
    problem: str


class _Pickles(dg.UPathIOManager):
    extension = ""  # as Dagster's FilesystemIOManager names its files

    def __init__(self, base_dir: str):
        super().__init__(base_path=UPath(base_dir))

    def dump_to_path(self, context: dg.OutputContext, obj, path: UPath):
        with path.open("wb") as file:
            pickle.dump(obj, file, pickle.HIGHEST_PROTOCOL)

    def load_from_path(self, context: dg.InputContext, path: UPath):
        try:
            with path.open("rb") as file:
                return pickle.load(file)
        except UNREADABLE as error:
            problem = f"{type(error).__name__}: {error}"
            if context.has_asset_partitions and len(context.asset_partition_keys) > 1:
                return UnreadableValue(str(path), problem)
            raise StoredValueError(
                f"{path}: the stored value of {context.asset_key.to_user_string()} cannot be "
                f"read ({problem}); it was written by another version of the pipeline or cut "
                "short. Materialize that asset again (the Dagster UI's Materialize, or make run)."
            ) from error


class StoredValues(dg.ConfigurableIOManagerFactory):
    """Pickled asset values under ``base_dir`` (one file per asset and partition), as Dagster's
    ``FilesystemIOManager`` keeps them, read back as described in the module docstring."""

    base_dir: str

    def create_io_manager(self, context) -> _Pickles:
        return _Pickles(base_dir=self.base_dir)

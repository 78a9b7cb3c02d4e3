"""The MLflow loader module of a registered motion library: shipped inside the model folder
beside the ``motion`` package (a top-level module there, ``served_library``), so the model still
loads with nothing of this project installed.

It is :mod:`motion.serving`'s predictor with one addition that needs MLflow, which ``motion/``
never imports: a recording the library refuses (NaN, times that go back, other channels) is
raised as an ``MlflowException``, so that ``mlflow models serve`` answers HTTP 400 with the
library's own one-line message instead of its generic "unexpected error".
"""

from __future__ import annotations

from mlflow.exceptions import MlflowException
from mlflow.protos.databricks_pb2 import INVALID_PARAMETER_VALUE

from motion.capture import CaptureError
from motion.library import LibraryError
from motion.serving import LibraryPredictor
from motion.serving import _load_pyfunc as load_predictor

LOADER_MODULE = "served_library"  # the name this file has inside a model folder


class ServedLibrary:
    """The object MLflow's pyfunc wrapper calls: recognition, refusals as MLflow errors."""

    def __init__(self, predictor: LibraryPredictor):
        self.predictor = predictor

    def predict(self, model_input, params: dict | None = None):
        try:
            return self.predictor.predict(model_input, params)
        except (LibraryError, CaptureError, ValueError) as error:
            raise MlflowException(str(error), error_code=INVALID_PARAMETER_VALUE) from None


def _load_pyfunc(data_path: str) -> ServedLibrary:
    """MLflow's entry point: ``data_path`` is the library file logged with the model."""
    return ServedLibrary(load_predictor(data_path))

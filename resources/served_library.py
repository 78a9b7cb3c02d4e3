"""The MLflow loader module of a registered motion library: shipped inside the model folder
beside the ``motion`` package (a top-level module there, ``served_library``), so the model still
loads with nothing of this project installed.

It is :mod:`motion.library.serving`'s predictor with one addition that needs MLflow, which
``motion/`` never imports: a recording the library refuses (NaN, times that go back, other channels)
is raised as an ``MlflowException``, so that ``mlflow models serve`` answers HTTP 400 with the
library's own one-line message instead of its generic "unexpected error".

Whether it runs inside the scoring server (where the request deadline applies) is MLflow's
private ``_MLFLOW_IS_IN_SERVING_ENVIRONMENT``, which ``mlflow models serve`` sets; this module
is its only user, and tests/pipelines/test_private_library_names.py fails if an upgrade moves
it.
"""

from __future__ import annotations

import logging
import time

from mlflow.environment_variables import (
    _MLFLOW_IS_IN_SERVING_ENVIRONMENT,
    MLFLOW_SCORING_SERVER_REQUEST_TIMEOUT,
)
from mlflow.exceptions import MlflowException
from mlflow.protos.databricks_pb2 import (
    DEADLINE_EXCEEDED,
    INVALID_PARAMETER_VALUE,
    REQUEST_LIMIT_EXCEEDED,
)

from motion.data.capture import CaptureError
from motion.library import LibraryError
from motion.library.serving import (
    REQUEST_ARRIVED,
    LibraryPredictor,
    RequestTimedOut,
    RequestTooLarge,
)
from motion.library.serving import _load_pyfunc as load_predictor

LOADER_MODULE = "served_library"  # the name this file has inside a model folder
_log = logging.getLogger(LOADER_MODULE)


class RequestTooLargeError(MlflowException):
    """MLflow has no error code for HTTP 413 (its REQUEST_LIMIT_EXCEEDED is a 429, "try later",
    which a request too large for any time is not): the status, set here."""

    def get_http_status_code(self) -> int:
        return 413


class ServedLibrary:
    """The object MLflow's pyfunc wrapper calls: recognition, refusals as MLflow errors.

    In a scoring server (MLflow sets ``_MLFLOW_IS_IN_SERVING_ENVIRONMENT``) recognition stops
    at the server's request timeout, so that a request the client gave up on (HTTP 504) does
    not keep the server busy: counted from the request's arrival under ``make serve``
    (``motion.library.serving.REQUEST_ARRIVED``), from the start of recognition under plain ``mlflow
    models serve``.
    """

    def __init__(self, predictor: LibraryPredictor):
        self.predictor = predictor

    def predict(self, model_input, params: dict | None = None):
        deadline = None
        if _MLFLOW_IS_IN_SERVING_ENVIRONMENT.get():
            arrived = REQUEST_ARRIVED.get()  # make serve's wrapper knows; else: from now
            start = time.monotonic() if arrived is None else arrived
            deadline = start + MLFLOW_SCORING_SERVER_REQUEST_TIMEOUT.get()
        try:
            return self.predictor.predict(model_input, params, deadline=deadline)
        except RequestTooLarge as error:
            raise RequestTooLargeError(str(error), error_code=REQUEST_LIMIT_EXCEEDED) from None
        except RequestTimedOut as error:
            # the client has had its 504 already: the server's log is where this is seen
            _log.warning("%s", error)
            raise MlflowException(str(error), error_code=DEADLINE_EXCEEDED) from None
        except (LibraryError, CaptureError, ValueError) as error:
            raise MlflowException(str(error), error_code=INVALID_PARAMETER_VALUE) from None


def _load_pyfunc(data_path: str) -> ServedLibrary:
    """MLflow's entry point: ``data_path`` is the library file logged with the model."""
    return ServedLibrary(load_predictor(data_path))

"""`make serve`: MLflow's scoring server for a registered motion library, with the limits that
server lacks in front of it.

``python -m resources.library_server models:/motion-blocks-dmp/latest --host 127.0.0.1 --port
5001`` serves MLflow's own FastAPI app (``mlflow.pyfunc.scoring_server.init``: the same routes,
payloads and answers as ``mlflow models serve``) behind :class:`RequestLimits`, an ASGI
wrapper that refuses, before MLflow reads a byte of the body:

- a request without a Content-Type (MLflow answers it with a 500): 415, one line;
- a body above ``MOTION_SERVE_MAX_BYTES`` (``motion.settings.SERVE_MAX_BYTES``): 413, one
  line, as soon as its Content-Length or the bytes received so far pass the limit.

The rest travels with the model itself (``resources.served_library``), so that ``mlflow models
serve`` and a Docker image of the model keep it: the frame limit (413), the value checks of the
CLI (400), recognition that stops at the server's timeout, and strict JSON out.
"""

from __future__ import annotations

import argparse
import json
import time

from motion.library.serving import REQUEST_ARRIVED
from motion.settings import SERVE_MAX_BYTES, limit_from_environment

CONTENT_TYPES = "application/json, text/csv or application/vnd.apache.parquet"
TIMEOUT_MESSAGE = (
    "the request took longer than the server's timeout of {seconds} s "
    "(MLFLOW_SCORING_SERVER_REQUEST_TIMEOUT): send fewer frames per request"
)


def request_timeout() -> int:
    """The scoring server's request timeout in seconds (MLflow's setting, 60 by default)."""
    from mlflow.environment_variables import MLFLOW_SCORING_SERVER_REQUEST_TIMEOUT

    return MLFLOW_SCORING_SERVER_REQUEST_TIMEOUT.get()


def max_bytes_setting() -> int:
    """The byte limit of a request body: ``MOTION_SERVE_MAX_BYTES`` or ``SERVE_MAX_BYTES``."""
    try:
        return limit_from_environment("MOTION_SERVE_MAX_BYTES", SERVE_MAX_BYTES, "bytes")
    except ValueError as error:
        raise SystemExit(str(error)) from None


class RequestLimits:
    """ASGI middleware in front of ``app`` for ``POST /invocations``: a Content-Type is
    required (415 otherwise) and the body may hold at most ``max_bytes`` bytes (413 otherwise,
    without reading further). Everything else passes through untouched."""

    def __init__(self, app, max_bytes: int):
        self.app = app
        self.max_bytes = max_bytes

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http" or scope["path"] != "/invocations":
            await self.app(scope, receive, send)
            return
        # the model's deadline runs from here (MLflow runs predict in a thread, which gets a
        # copy of this context)
        REQUEST_ARRIVED.set(time.monotonic())
        headers = {
            name.decode("latin-1").lower(): value.decode("latin-1")
            for name, value in scope["headers"]
        }
        if not headers.get("content-type", "").strip():
            await refuse(send, 415, f"the request has no Content-Type: send {CONTENT_TYPES}")
            return
        length = headers.get("content-length", "").strip()
        if length.isdigit() and int(length) > self.max_bytes:
            await refuse(send, 413, self.too_large(f"{int(length):,} bytes"))
            return
        body = bytearray()
        more = True
        while more:
            message = await receive()
            if message["type"] == "http.disconnect":
                return
            body += message.get("body", b"")
            if len(body) > self.max_bytes:
                await refuse(send, 413, self.too_large(f"more than {self.max_bytes:,} bytes"))
                return
            more = message.get("more_body", False)

        delivered = False

        async def replay():
            """The body once, as one message; then whatever the client sends (a disconnect)."""
            nonlocal delivered
            if delivered:
                return await receive()
            delivered = True
            return {"type": "http.request", "body": bytes(body), "more_body": False}

        await self.app(scope, replay, self.strict_timeout(send))

    def strict_timeout(self, send):
        """``send`` with MLflow's 504 (its plain-text "Request processing time exceeded limit",
        labelled JSON) as MLflow's JSON error body."""
        timed_out = False

        async def sending(message):
            nonlocal timed_out
            if message["type"] == "http.response.start" and message["status"] == 504:
                timed_out = True
                return
            if timed_out and message["type"] == "http.response.body":
                await refuse(send, 504, TIMEOUT_MESSAGE.format(seconds=request_timeout()))
                return
            await send(message)

        return sending

    def too_large(self, size: str) -> str:
        return (
            f"the request body holds {size}, above the limit of {self.max_bytes:,} bytes "
            "(MOTION_SERVE_MAX_BYTES): send the recordings in several requests"
        )


async def refuse(send, status: int, message: str) -> None:
    """Answer ``status`` with MLflow's error body: ``{"error_code": ..., "message": ...}``."""
    codes = {413: "REQUEST_LIMIT_EXCEEDED", 415: "BAD_REQUEST", 504: "DEADLINE_EXCEEDED"}
    body = json.dumps({"error_code": codes[status], "message": message}).encode()
    headers = [(b"content-type", b"application/json"), (b"content-length", b"%d" % len(body))]
    # the client may still be sending a body we will not read: close after answering
    headers.append((b"connection", b"close"))
    await send({"type": "http.response.start", "status": status, "headers": headers})
    await send({"type": "http.response.body", "body": body})


def build_app(model_uri: str, max_bytes: int):
    """MLflow's scoring app for the pyfunc model at ``model_uri``, behind RequestLimits."""
    from mlflow.pyfunc import scoring_server

    model = scoring_server.load_model_with_mlflow_config(model_uri)
    return RequestLimits(scoring_server.init(model), max_bytes)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        prog="python -m resources.library_server",
        description="Serve a registered motion library (MLflow's scoring protocol) with limits.",
    )
    parser.add_argument("model_uri", help="e.g. models:/motion-blocks-dmp/latest")
    parser.add_argument("--host", default="127.0.0.1")
    parser.add_argument("--port", type=int, default=5001)
    args = parser.parse_args(argv)
    max_bytes = max_bytes_setting()
    import uvicorn

    uvicorn.run(build_app(args.model_uri, max_bytes), host=args.host, port=args.port)


if __name__ == "__main__":
    main()

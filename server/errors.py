"""The protocol's error codes, the exception that carries one, and the error reply.

Every error the services answer or publish is ``{"error": "<code>", "message": "..."}`` with a
code of :data:`ERROR_CODES` (``docs/protocol.md``); inside occtrack it is a :class:`SchemaError`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Literal

from occtrack.errors import InputError

#: The ``error`` of an error reply, described in :data:`ERROR_CODES`.
ErrorCode = Literal[
    "not_json",
    "bad_encoding",
    "too_large",
    "bad_version",
    "missing_field",
    "unknown_field",
    "wrong_type",
    "not_finite",
    "out_of_range",
    "wrong_dimension",
    "cov_not_symmetric",
    "cov_not_psd",
    "unknown_method",
    "bad_scenario",
    "bad_key",
    "busy",
    "deadline_exceeded",
    "out_of_order",
    "planner_failed",
    "shutting_down",
    "internal",
]

ERROR_CODES: dict[ErrorCode, str] = {
    "not_json": "the payload is not UTF-8 JSON (or repeats a key, or nests too deep)",
    "bad_encoding": "the payload's Zenoh encoding is neither application/json nor unset",
    "too_large": "the payload is over the service's size limit",
    "bad_version": "the version field is missing, not 1, or not an integer",
    "missing_field": "a required field is absent",
    "unknown_field": "a field the schema does not define",
    "wrong_type": "a field has the wrong JSON type",
    "not_finite": "a number is NaN or infinite (or overflows a double)",
    "out_of_range": "a number is outside its allowed range",
    "wrong_dimension": "an array has the wrong length or shape",
    "cov_not_symmetric": "cov differs from its transpose beyond the tolerance",
    "cov_not_psd": "cov has a negative eigenvalue beyond the tolerance",
    "unknown_method": "method names no registered planner",
    "bad_scenario": "the scenario object fails scenario validation",
    "bad_key": "the key expression does not name one team (wildcards, bad characters)",
    "busy": "the service queue is full, or it serves its maximum number of teams",
    "deadline_exceeded": "deadline_ms ran out before planning started (queued, or building the team's planner)",
    "out_of_order": "a measurement or observation message is older than what the service already fused",
    "planner_failed": "the planner raised or returned non-finite controls",
    "shutting_down": "the service stopped before answering",
    "internal": "a bug in the service; the message says what happened",
}


class SchemaError(InputError):
    """A message that breaks the protocol: ``code`` (see :data:`ERROR_CODES`) and a message."""

    def __init__(self, code: ErrorCode, message: str) -> None:
        if code not in ERROR_CODES:  # a bug in occtrack, not input
            raise ValueError(f"unknown error code {code!r}")
        super().__init__(message)
        self.code = code
        self.message = message

    def payload(self) -> bytes:
        return ErrorReply(self.code, self.message).encode()


@dataclass(frozen=True)
class ErrorReply:
    """``{"error": "<code>", "message": "..."}``: the payload of every error (no version field,
    so that it can be produced before the request's version is known)."""

    error: str
    message: str

    def encode(self) -> bytes:
        obj = {"error": self.error, "message": self.message}
        return json.dumps(obj, allow_nan=False, separators=(",", ":")).encode("utf-8")


def decode_error_reply(payload: bytes) -> ErrorReply:
    """The error in an error reply; a payload that is not one becomes ``internal``."""
    try:
        obj = json.loads(bytes(payload).decode("utf-8"))
        if isinstance(obj, dict) and isinstance(obj.get("error"), str) and isinstance(obj.get("message"), str):
            return ErrorReply(obj["error"], obj["message"])
    except (ValueError, RecursionError):
        pass
    return ErrorReply("internal", f"malformed error reply: {bytes(payload)[:200]!r}")

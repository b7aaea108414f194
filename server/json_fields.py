"""JSON payloads of the occtrack services: parsing with limits, and field checks that name the
field and the problem (:class:`~server.errors.SchemaError` with a code of ``ERROR_CODES``).

Shared by :mod:`server.schema` (planner messages), :mod:`server.estimator_schema` and
:mod:`server.measurements`.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np

from server.errors import SchemaError

#: The protocol version this module speaks; messages with another ``version`` are refused.
SCHEMA_VERSION = 1
#: Zenoh encoding of every payload.
ENCODING = "application/json"
#: Encodings accepted on input (``zenoh/bytes`` is what a client sends when it sets none).
ACCEPTED_ENCODINGS = ("application/json", "text/json", "zenoh/bytes", "")
#: Default limit of a request payload (bytes); services make it configurable.
DEFAULT_MAX_PAYLOAD_BYTES = 1 << 20
#: Largest team the planner accepts (the scenario's ``quadrotors.count`` maximum).
MAX_QUADS = 64
#: Largest planning horizon (the scenario's ``planner.horizon`` maximum), steps.
MAX_HORIZON = 100
#: Largest ``deadline_ms`` accepted, ms.
MAX_DEADLINE_MS = 60_000.0
#: Largest magnitude of a position (m), velocity (m/s) or time (s).
MAX_ABS_STATE = 1e6
#: Largest magnitude of a covariance entry (SI units squared).
MAX_ABS_COV = 1e12
#: Relative tolerance of the symmetry and positive-semidefiniteness checks of ``cov``.
COV_TOLERANCE = 1e-9

# --------------------------------------------------------------------------- parsing helpers


def _reject_constant(name: str) -> Any:
    raise SchemaError("not_finite", f"payload: {name} is not a finite number (JSON has no NaN or infinity)")


def _unique_object(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    result: dict[str, Any] = {}
    for key, value in pairs:
        if key in result:
            raise SchemaError("not_json", f"{key}: the key appears twice in one object")
        result[key] = value
    return result


def parse_json_object(payload: bytes | bytearray | memoryview | str, max_bytes: int | None = None) -> dict[str, Any]:
    """The JSON object in ``payload``, with ``version`` checked; NaN, infinity and repeated keys refused."""
    if isinstance(payload, str):
        payload = payload.encode("utf-8", errors="surrogatepass")
    data = bytes(payload)
    if max_bytes is not None and len(data) > max_bytes:
        raise SchemaError("too_large", f"payload: {len(data)} bytes is over the limit of {max_bytes} bytes")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise SchemaError("not_json", f"payload: not UTF-8 ({exc.reason} at byte {exc.start})") from None
    try:
        value = json.loads(text, parse_constant=_reject_constant, object_pairs_hook=_unique_object)
    except SchemaError:
        raise
    except RecursionError:
        raise SchemaError("not_json", "payload: nested too deeply") from None
    except json.JSONDecodeError as exc:
        raise SchemaError(
            "not_json", f"payload: not JSON ({exc.msg} at line {exc.lineno} column {exc.colno})"
        ) from None
    except ValueError as exc:  # e.g. an integer literal with more than 4300 digits
        raise SchemaError("not_json", f"payload: not JSON ({exc})") from None
    if not isinstance(value, dict):
        raise SchemaError("wrong_type", f"payload: expected a JSON object, got {_json_type(value)}")
    if "version" not in value:
        raise SchemaError("bad_version", f"version: required field is missing (this is version {SCHEMA_VERSION})")
    version = value["version"]
    if isinstance(version, bool) or not isinstance(version, int) or version != SCHEMA_VERSION:
        raise SchemaError(
            "bad_version", f"version: unsupported version {version!r}, this service speaks {SCHEMA_VERSION}"
        )
    return value


def _json_type(value: Any) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, (int, float)):
        return "a number"
    if isinstance(value, str):
        return "a string"
    if isinstance(value, list):
        return "an array"
    if isinstance(value, dict):
        return "an object"
    return type(value).__name__


def check_fields(obj: Mapping[str, Any], required: Iterable[str], optional: Iterable[str], where: str = "") -> None:
    """Refuse missing required fields and fields outside ``required`` and ``optional``."""
    required = tuple(required)
    allowed = set(required) | set(optional) | {"version"}
    for name in required:
        if name not in obj:
            raise SchemaError("missing_field", f"{where}{name}: required field is missing")
    for name in obj:
        if name not in allowed:
            raise SchemaError("unknown_field", f"{where}{name}: unknown field (allowed: {', '.join(sorted(allowed))})")


def number(value: Any, field: str, lo: float | None = None, hi: float | None = None, integer: bool = False) -> float:
    """A finite JSON number (not a boolean) inside ``[lo, hi]``; an ``int`` when ``integer``."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise SchemaError("wrong_type", f"{field}: expected a number, got {_json_type(value)}")
    if integer:
        if isinstance(value, float) and not (math.isfinite(value) and value.is_integer()):
            raise SchemaError("wrong_type", f"{field}: expected an integer, got {value!r}")
        value = int(value)
    else:
        try:
            value = float(value)
        except OverflowError:
            raise SchemaError("not_finite", f"{field}: {str(value)[:20]}... overflows a double") from None
        if not math.isfinite(value):
            raise SchemaError("not_finite", f"{field}: must be finite, got {value!r}")
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        raise SchemaError("out_of_range", f"{field}: must be in [{lo}, {hi}], got {value!r}")
    return value


def array(value: Any, field: str, shape: tuple[int | None, ...], bound: float) -> np.ndarray:
    """A nested JSON array of finite numbers with ``shape`` (``None``: any length >= 1)."""

    def walk(item: Any, depth: int, path: str) -> Any:
        if depth == len(shape):
            return number(item, path, -bound, bound)
        if not isinstance(item, list):
            raise SchemaError("wrong_type", f"{path}: expected an array, got {_json_type(item)}")
        want = shape[depth]
        if (want is None and not item) or (want is not None and len(item) != want):
            expected = "at least 1" if want is None else str(want)
            raise SchemaError("wrong_dimension", f"{path}: expected {expected} items, got {len(item)}")
        return [walk(x, depth + 1, f"{path}[{i}]") for i, x in enumerate(item)]

    result = np.array(walk(value, 0, field), dtype=float)
    result.flags.writeable = False
    return result


def check_covariance(cov: np.ndarray, field: str = "cov") -> None:
    """Refuse a covariance that is not symmetric positive semidefinite (relative tolerance)."""
    scale = max(1.0, float(np.max(np.abs(cov))))
    asym = float(np.max(np.abs(cov - cov.T)))
    if asym > COV_TOLERANCE * scale:
        i, j = np.unravel_index(int(np.argmax(np.abs(cov - cov.T))), cov.shape)
        raise SchemaError(
            "cov_not_symmetric",
            f"{field}: not symmetric, {field}[{i}][{j}] = {float(cov[i, j])!r} but {field}[{j}][{i}] = "
            f"{float(cov[j, i])!r}",
        )
    smallest = float(np.linalg.eigvalsh(0.5 * (cov + cov.T))[0])
    if smallest < -COV_TOLERANCE * scale * cov.shape[0]:
        raise SchemaError("cov_not_psd", f"{field}: not positive semidefinite, smallest eigenvalue {smallest:.6g}")


def _encode(obj: Mapping[str, Any]) -> bytes:
    return json.dumps(obj, allow_nan=False, separators=(",", ":")).encode("utf-8")


# --------------------------------------------------------------------------------- messages

"""Zenoh session settings of the occtrack services and clients, safe by default.

Every session occtrack opens comes from :func:`build_config`, is checked by
:func:`check_config` and opened by :func:`open_session`; nothing opens a session from
Zenoh's defaults (which scout by multicast and gossip and listen on every interface).

* Default (services): peer mode, listen on ``tcp/127.0.0.1:7447``, connect nowhere,
  multicast and gossip scouting off. Clients default to connecting to that endpoint.
* ``config_file`` (``--config FILE.json5``) replaces the defaults entirely: routers, TLS,
  access control. ``listen``/``connect`` given next to it override its endpoints.
* The check refuses multicast or gossip scouting and endpoints that are not loopback
  (127.0.0.0/8, ``::1``, ``localhost``, Unix sockets) unless the file asks for them
  explicitly with ``metadata: { occtrack: { allow_network: true } }``. Zenoh's own defaults
  count as enabled: a file must say ``scouting: { multicast: { enabled: false },
  gossip: { enabled: false } }`` or allow the network.
"""

from __future__ import annotations

import ipaddress
import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, get_args

from occtrack.errors import InputError

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
#: Zenoh session modes.
SessionMode = Literal["peer", "client", "router"]
MODES: tuple[SessionMode, ...] = get_args(SessionMode)
#: Metadata key a user's file sets to ``true`` to allow non-loopback endpoints and scouting.
ALLOW_NETWORK_KEY = ("occtrack", "allow_network")


@dataclass(frozen=True)
class ZenohSettings:
    """How to open one Zenoh session. Endpoints are Zenoh locators, e.g. ``tcp/127.0.0.1:7447``."""

    mode: SessionMode = "peer"
    listen: tuple[str, ...] = (DEFAULT_ENDPOINT,)
    connect: tuple[str, ...] = ()
    #: A JSON5 Zenoh config that replaces the defaults (mode, listen, connect are then ignored
    #: unless given in ``listen_override`` / ``connect_override``).
    config_file: Path | None = None
    listen_override: tuple[str, ...] | None = None
    connect_override: tuple[str, ...] | None = None
    #: Seconds to wait for the first peer or router after opening (0: do not wait).
    connect_wait_s: float = 0.0

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise InputError(f"mode: must be one of {', '.join(MODES)}, got {self.mode!r}")
        if self.connect_wait_s < 0:
            raise InputError(f"connect_wait_s: must be >= 0 s, got {self.connect_wait_s}")


def service_settings(
    config_file: Path | None = None,
    listen: list[str] | None = None,
    connect: list[str] | None = None,
    mode: SessionMode | None = None,
    default_listen: str = DEFAULT_ENDPOINT,
) -> ZenohSettings:
    """The settings of ``occtrack serve ...`` from its ``--config``/``--listen``/``--connect``/``--mode`` options.

    ``mode`` (default peer; ``router`` for ``occtrack serve router``) applies to the built-in
    config only; a ``client`` session listens nowhere unless ``listen`` says so and must be
    given ``connect`` (a router, e.g. ``occtrack serve router``): with gossip off, peers do not
    reach each other through a router.
    """
    if config_file is not None:
        if mode is not None:
            raise InputError("--mode: not with --config (set mode in the config file)")
        return ZenohSettings(
            config_file=Path(config_file),
            listen_override=tuple(listen) if listen else None,
            connect_override=tuple(connect) if connect else None,
        )
    mode = mode or "peer"
    if mode == "client" and not connect:
        raise InputError("--mode client: needs --connect ENDPOINT (the router to connect to)")
    default = () if mode == "client" else (default_listen,)
    return ZenohSettings(mode=mode, listen=tuple(listen) if listen else default, connect=tuple(connect or ()))


def client_settings(connect: str | list[str] = DEFAULT_ENDPOINT, wait_s: float = 5.0) -> ZenohSettings:
    """A client-side peer that listens nowhere and connects to the service's endpoint(s)."""
    endpoints = (connect,) if isinstance(connect, str) else tuple(connect)
    return ZenohSettings(mode="peer", listen=(), connect=endpoints, connect_wait_s=wait_s)


def build_config(settings: ZenohSettings):
    """The ``zenoh.Config`` of ``settings``, already checked by :func:`check_config`."""
    import zenoh

    if settings.config_file is not None:
        path = Path(settings.config_file)
        try:
            text = path.read_text(encoding="utf-8")
        except OSError as exc:
            raise InputError(f"--config {path}: cannot read ({exc.strerror})") from None
        try:
            config = zenoh.Config.from_json5(text)
        except Exception as exc:  # zenoh.ZError: the message shows the line and column
            raise InputError(f"--config {path}: not a valid Zenoh JSON5 config: {exc}") from None
        if settings.listen_override is not None:
            _insert(config, "listen/endpoints", list(settings.listen_override), "--listen")
        if settings.connect_override is not None:
            _insert(config, "connect/endpoints", list(settings.connect_override), "--connect")
    else:
        config = zenoh.Config()
        _insert(config, "mode", settings.mode, "mode")
        _insert(config, "listen/endpoints", list(settings.listen), "--listen")
        _insert(config, "connect/endpoints", list(settings.connect), "--connect")
        _insert(config, "scouting/multicast/enabled", False, "scouting")
        _insert(config, "scouting/gossip/enabled", False, "scouting")
    check_config(config)
    return config


def _insert(config, key: str, value: Any, option: str) -> None:
    try:
        config.insert_json5(key, json.dumps(value))
    except Exception as exc:
        raise InputError(f"{option}: {value!r} rejected by Zenoh: {_zenoh_reason(exc)}") from None


def _zenoh_reason(exc: Exception) -> str:
    """The human part of a Zenoh error: its message without Rust source paths and debug wrappers."""
    import re

    text = str(exc)
    match = re.search(r'msg: "(.*?)"', text)
    reason = match.group(1) if match else text
    reason = re.sub(r"\s+at \S+\.rs:\d+\.?", "", reason)
    return reason.strip().rstrip(".")


def _get(config, key: str) -> Any:
    try:
        return json.loads(config.get_json(key))
    except Exception:
        return None


def allows_network(config) -> bool:
    """Whether the config's ``metadata.occtrack.allow_network`` is ``true``."""
    metadata = _get(config, "metadata")
    for key in ALLOW_NETWORK_KEY:
        if not isinstance(metadata, dict):
            return False
        metadata = metadata.get(key)
    return metadata is True


def _endpoint_list(value: Any, mode: Any) -> list[str]:
    """Endpoints of ``listen/endpoints`` in ``mode``: a list, or a per-mode object of lists
    (Zenoh's default: ``{router: [...], peer: [...]}``; a mode without an entry has none)."""
    if value is None:
        return []
    if isinstance(value, str):
        return [value]
    if isinstance(value, list):
        return [str(v) for v in value]
    if isinstance(value, dict):
        return _endpoint_list(value.get(mode), mode)
    return [str(value)]


def configured_endpoints(settings: ZenohSettings) -> tuple[list[str], list[str]]:
    """The listen and connect endpoints the session of ``settings`` is configured with."""
    config = build_config(settings)
    mode = _get(config, "mode")
    return (
        _endpoint_list(_get(config, "listen/endpoints"), mode),
        _endpoint_list(_get(config, "connect/endpoints"), mode),
    )


def is_loopback_endpoint(endpoint: str) -> bool:
    """``tcp/127.0.0.1:7447``, ``tls/localhost:7447``, ``udp/[::1]:7447``, ``unixsock-stream/...``."""
    locator = endpoint.split("#", 1)[0].split("?", 1)[0]
    protocol, _, address = locator.partition("/")
    if protocol.startswith("unixsock") or protocol == "unixpipe":
        return True
    if address.startswith("["):
        host = address[1 : address.find("]")] if "]" in address else address
    else:
        host = address.rsplit(":", 1)[0]
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def config_problems(config) -> list[str]:
    """What makes ``config`` unsafe on a shared machine; empty when it is safe."""
    problems = []
    for key in ("scouting/multicast/enabled", "scouting/gossip/enabled"):
        if _get(config, key) is not False:  # unset means Zenoh's default: enabled
            problems.append(f"{key} is not false")
    mode = _get(config, "mode")
    for key in ("listen/endpoints", "connect/endpoints"):
        for endpoint in _endpoint_list(_get(config, key), mode):
            if not is_loopback_endpoint(endpoint):
                problems.append(f"{key} has the non-loopback endpoint {endpoint!r}")
    if mode not in MODES:
        problems.append(f"mode is {mode!r}, not one of {', '.join(MODES)} (set it explicitly)")
    return problems


def check_config(config) -> None:
    """Refuse scouting and non-loopback endpoints unless the config allows the network."""
    problems = config_problems(config)
    network = [p for p in problems if not p.startswith("mode ")]
    if problems and not (allows_network(config) and len(network) == len(problems)):
        hint = " (set them explicitly"
        if network:  # the opt-in lifts the scouting and endpoint checks, never the mode one
            hint += (
                ", or, for scouting and non-loopback endpoints, put metadata: "
                "{ occtrack: { allow_network: true } } in your --config file"
            )
        raise InputError("unsafe Zenoh config: " + "; ".join(problems) + hint + ")")


def open_session(settings: ZenohSettings):
    """Open a checked session; with ``connect_wait_s`` > 0, wait for a peer or router and
    close the session and raise :class:`ConnectionError` if none comes (Zenoh does not raise
    on a failed connect in peer mode; a client-mode session that cannot connect fails to
    open, which is raised as :class:`ConnectionError` too)."""
    import zenoh

    config = build_config(settings)
    try:
        session = zenoh.open(config)
    except zenoh.ZError as exc:  # e.g. a client-mode session that cannot reach its router, a port in use
        raise ConnectionError(f"cannot open the Zenoh session: {exc}") from None
    if settings.connect_wait_s > 0:
        try:
            wait_for_peer(session, settings.connect_wait_s)
        except BaseException:
            session.close()
            raise
    return session


def wait_for_peer(session, timeout_s: float) -> None:
    """Block until ``session`` has a peer or a router, at most ``timeout_s`` seconds."""
    deadline = time.monotonic() + timeout_s
    while True:
        info = session.info
        if info.peers_zid() or info.routers_zid():
            return
        if time.monotonic() >= deadline:
            raise ConnectionError(f"no Zenoh peer or router reachable within {timeout_s:g} s")
        time.sleep(0.01)


def undeclare_all(entities: list) -> None:
    """Undeclare Zenoh entities (subscribers, queryables, publishers, tokens) newest first and
    empty the list; an entity whose session is already gone raises, which is harmless here."""
    for entity in reversed(entities):
        try:
            entity.undeclare()
        except Exception:  # noqa: BLE001 - closing must go on whatever one entity says
            pass
    entities.clear()

"""Zenoh session settings: safe defaults, --config replacing them, and the safety check.

No test here opens a session on anything but loopback."""

import json

import pytest

from occtrack.errors import InputError
from server.config import (
    ZenohSettings,
    build_config,
    client_settings,
    config_problems,
    is_loopback_endpoint,
    open_session,
    service_settings,
)
from server.testing import loopback_endpoint


def get(config, key):
    return json.loads(config.get_json(key))


def test_default_service_config_is_safe():
    config = build_config(service_settings())
    assert get(config, "mode") == "peer"
    assert get(config, "listen/endpoints") == ["tcp/127.0.0.1:7447"]
    assert get(config, "connect/endpoints") == []
    assert get(config, "scouting/multicast/enabled") is False
    assert get(config, "scouting/gossip/enabled") is False
    assert config_problems(config) == []


def test_listen_and_connect_overrides():
    config = build_config(service_settings(None, ["tcp/127.0.0.1:9001"], ["tcp/127.0.0.1:9002"]))
    assert get(config, "listen/endpoints") == ["tcp/127.0.0.1:9001"]
    assert get(config, "connect/endpoints") == ["tcp/127.0.0.1:9002"]
    client = build_config(client_settings("tcp/127.0.0.1:9003"))
    assert get(client, "listen/endpoints") == [] and get(client, "connect/endpoints") == ["tcp/127.0.0.1:9003"]


@pytest.mark.parametrize(
    "endpoint, loopback",
    [
        ("tcp/127.0.0.1:7447", True),
        ("tcp/127.3.2.1:7447", True),
        ("tcp/[::1]:7447", True),
        ("tls/localhost:7447", True),
        ("udp/127.0.0.1:7447#iface=lo", True),
        ("unixsock-stream//tmp/z.sock", True),
        ("tcp/0.0.0.0:7447", False),
        ("tcp/[::]:7447", False),
        ("tcp/192.168.1.2:7447", False),
        ("tcp/example.com:7447", False),
    ],
)
def test_loopback_detection(endpoint, loopback):
    assert is_loopback_endpoint(endpoint) is loopback


def test_unsafe_cli_endpoint_is_refused():
    with pytest.raises(InputError, match="non-loopback endpoint 'tcp/0.0.0.0:7447'"):
        build_config(service_settings(None, ["tcp/0.0.0.0:7447"]))


def test_config_file_replaces_defaults(tmp_path):
    path = tmp_path / "z.json5"
    path.write_text(
        '{ mode: "client", connect: { endpoints: ["tcp/127.0.0.1:9100"] }, // comment\n'
        "  scouting: { multicast: { enabled: false }, gossip: { enabled: false } } }"
    )
    config = build_config(service_settings(path))
    assert get(config, "mode") == "client"
    assert get(config, "connect/endpoints") == ["tcp/127.0.0.1:9100"]
    overridden = build_config(service_settings(path, ["tcp/127.0.0.1:9101"], None))
    assert get(overridden, "listen/endpoints") == ["tcp/127.0.0.1:9101"]


def test_config_file_with_scouting_left_on_is_refused(tmp_path):
    path = tmp_path / "z.json5"
    path.write_text('{ mode: "peer", listen: { endpoints: ["tcp/127.0.0.1:9100"] } }')
    with pytest.raises(InputError, match="scouting/multicast/enabled is not false.*scouting/gossip/enabled"):
        build_config(service_settings(path))


def test_config_file_can_allow_the_network_explicitly(tmp_path):
    path = tmp_path / "z.json5"
    path.write_text(
        '{ mode: "peer", listen: { endpoints: ["tcp/0.0.0.0:7447"] }, metadata: { occtrack: { allow_network: true } } }'
    )
    config = build_config(service_settings(path))  # checked, not opened
    assert "tcp/0.0.0.0:7447" in get(config, "listen/endpoints")


def test_bad_config_files(tmp_path):
    with pytest.raises(InputError, match="cannot read"):
        build_config(service_settings(tmp_path / "missing.json5"))
    path = tmp_path / "z.json5"
    path.write_text("{ mode: ")
    with pytest.raises(InputError, match="not a valid Zenoh JSON5 config"):
        build_config(service_settings(path))
    path.write_text("{ bogus: 1 }")
    with pytest.raises(InputError, match="bogus"):
        build_config(service_settings(path))
    with pytest.raises(InputError, match="mode"):
        ZenohSettings(mode="satellite")


def test_failed_connect_is_detected_and_session_closed():
    with pytest.raises(ConnectionError, match="no Zenoh peer"):
        open_session(client_settings(loopback_endpoint(), wait_s=0.2))

"""``occtrack view``: serve a running team's scene live to Foxglove (:mod:`server.view`)."""

from __future__ import annotations

import argparse

from server.config import DEFAULT_ENDPOINT


def register(subparsers) -> None:
    view = subparsers.add_parser(
        "view",
        help="serve a running team's scene live to Foxglove (beliefs, plans, PF-UCLT estimates)",
        description="Subscribe to a team's keys on a running service and serve its scene, estimates and solver "
        "statistics live to Foxglove (docs/visualisation.md). Needs pip install 'occtrack[viz]'. Stops on SIGINT "
        "or SIGTERM.",
    )
    view.add_argument("--team", required=True, help="team name")
    view.add_argument(
        "--connect",
        action="append",
        default=None,
        metavar="ENDPOINT",
        help=f"the service's (or router's) endpoint (repeatable; default {DEFAULT_ENDPOINT})",
    )
    view.add_argument(
        "--mode",
        default="peer",
        choices=("peer", "client"),
        help="session mode (default peer: connect straight to the service); client: through `occtrack serve "
        "router`, which a team of more than two processes needs (with gossip off, peers do not forward for each other)",
    )
    view.add_argument("--prefix", default="occtrack", help="key expression prefix (default occtrack)")
    view.add_argument(
        "--port", type=int, default=8765, help="port of the live view on 127.0.0.1 (default 8765; 0: any)"
    )
    view.add_argument("--wait", type=float, default=5.0, metavar="S", help="wait S seconds for the peer (default 5)")
    view.set_defaults(handler=run_view)


def run_view(args: argparse.Namespace) -> int:
    import sys

    from occtrack.errors import InputError
    from occtrack.recording.available import require_viz
    from server.config import ZenohSettings, client_settings
    from server.keys import is_prefix, is_team_name

    if not is_team_name(args.team):
        raise InputError(f"--team {args.team!r}: 1 to 64 letters, digits, '_', '.', '-' (not first)")
    if not is_prefix(args.prefix):
        raise InputError(f"--prefix {args.prefix!r}: key chunks of letters, digits, '_', '.', '-'")
    if not 0 <= args.port <= 65535:
        raise InputError(f"--port: must be 0 to 65535, got {args.port}")
    require_viz("view")
    from occtrack.recording import topics
    from occtrack.recording.sink import LiveSettings, Sink
    from server.signals import serve_until_signal
    from server.view import view

    connect = tuple(args.connect or [DEFAULT_ENDPOINT])
    if args.mode == "client":
        settings = ZenohSettings(mode="client", listen=(), connect=connect, connect_wait_s=args.wait)
    else:
        settings = client_settings(list(connect), wait_s=args.wait)
    with Sink(LiveSettings(port=args.port), metrics_schema=topics.TEAM_METRICS_SCHEMA) as sink:

        def on_ready(keys) -> None:
            print(f"live view: ws://127.0.0.1:{sink.port} (Foxglove: Open connection, Foxglove WebSocket)", flush=True)
            print(f"team {args.team}: subscribed to {', '.join(key for _, key in keys)}", flush=True)

        try:
            stats = serve_until_signal(lambda stop: view(settings, args.prefix, args.team, sink, stop, on_ready))
        except ConnectionError as exc:
            raise InputError(f"--connect {', '.join(args.connect or [DEFAULT_ENDPOINT])}: {exc}") from None
    print(
        f"occtrack view stopped: {stats.beliefs} beliefs, {stats.replies} plan replies, {stats.estimates} estimates, "
        f"{stats.refused} refused",
        file=sys.stderr,
        flush=True,
    )
    return 0

"""``occtrack serve agent --team T --quad I [--rounds K]``: one quadrotor of a decentralised team."""

from __future__ import annotations

import argparse

from server.config import DEFAULT_ENDPOINT


def register(services, add_zenoh_options) -> None:
    agent = services.add_parser(
        "agent",
        help="one quadrotor of a decentralised team: <prefix>/<team>/belief -> plans on agent/<i>/plan -> "
        "agent/<i>/cmd",
        description="Plan for quadrotor I of team T (docs/protocol.md, 'Decentralised agents'): on every belief "
        "of <prefix>/<team>/belief, K best-response rounds exchanging plans with the teammates on "
        "<prefix>/<team>/agent/<i>/plan, then the command on <prefix>/<team>/agent/<I>/cmd. By default a client "
        f"of the router at {DEFAULT_ENDPOINT} (`occtrack serve router`). Stops cleanly on SIGINT or SIGTERM.",
    )
    agent.add_argument("--team", required=True, help="team name")
    agent.add_argument("--quad", type=int, required=True, metavar="I", help="index of this agent's quadrotor, from 0")
    agent.add_argument(
        "--rounds", type=int, default=None, metavar="K", help="rounds per step (default: the scenario's planner.rounds)"
    )
    agent.add_argument(
        "--round-timeout",
        type=float,
        default=500.0,
        metavar="MS",
        help="longest wait for the live teammates' plans of one round, ms (default 500)",
    )
    add_zenoh_options(agent, DEFAULT_ENDPOINT)
    for action in agent._actions:  # the agent's default session differs from the services'
        if action.dest == "config":
            action.help = "Zenoh config file; replaces the safe default (client of the router, no scouting) entirely"
        elif action.dest == "listen":
            action.help = "listen endpoint (repeatable; default none: a client of the router)"
        elif action.dest == "connect":
            action.help = f"router to connect to (repeatable; default {DEFAULT_ENDPOINT})"
        elif action.dest == "mode":
            action.help = "session mode (default client; peer: with --listen or --connect, for a two-agent team)"
    agent.set_defaults(handler=run_agent)


def run_agent(args: argparse.Namespace) -> int:
    import logging
    import math
    import sys

    from occtrack.errors import InputError
    from server.agent_service import AgentSettings, serve
    from server.config import configured_endpoints, service_settings
    from server.signals import serve_until_signal

    logging.basicConfig(level=args.log_level, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    if not math.isfinite(args.round_timeout):
        raise InputError(f"--round-timeout: must be a finite number of ms, got {args.round_timeout}")
    settings = AgentSettings(
        team=args.team,
        agent=args.quad,
        prefix=args.prefix,
        rounds=args.rounds,
        round_timeout_s=args.round_timeout / 1e3,
    )
    mode, connect = args.mode, args.connect
    if args.config is None and mode is None and not args.listen:
        mode, connect = "client", connect or [DEFAULT_ENDPOINT]  # a team needs a hub: the router
    zenoh_settings = service_settings(args.config, args.listen, connect, mode, DEFAULT_ENDPOINT)

    def on_ready(service) -> None:
        listen, to = configured_endpoints(zenoh_settings)
        print(
            f"occtrack agent: quadrotor {args.quad} of team {args.team}, listening on "
            f"{', '.join(listen) if listen else 'nothing'}, connected to {', '.join(to) if to else 'nothing'}, "
            f"zid {service.session.zid()}",
            flush=True,
        )

    try:
        stats = serve_until_signal(lambda stop: serve(zenoh_settings, settings, stop, on_ready))
    except ConnectionError as exc:
        raise InputError(f"agent: {exc}") from None
    errors = ", ".join(f"{code} {count}" for code, count in sorted(stats.errors.items())) or "none"
    print(
        f"occtrack agent stopped: {stats.beliefs} beliefs ({stats.beliefs_dropped} dropped as stale), "
        f"{stats.cmds} cmds, {stats.plans_heard} plans heard ({stats.bad_plans} bad), "
        f"{stats.round_timeouts} rounds timed out, errors: {errors}",
        file=sys.stderr,
        flush=True,
    )
    return 0

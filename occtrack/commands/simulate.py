"""``occtrack simulate``, ``occtrack demo`` and ``occtrack scenario-keys``."""

from __future__ import annotations

import argparse
import contextlib
import sys
from pathlib import Path

from occtrack.commands.groups import endpoint, quiet_option, seed
from occtrack.commands.planner_help import method_help


def register(subparsers) -> None:
    sim = subparsers.add_parser(
        "simulate",
        help="run scripted MPC simulations of a scenario",
        description="Run closed-loop simulations (truth, occluding cameras, joint EKF, planner) of a scenario.",
    )
    from occtrack.scenario import SCENARIO_DIRS  # standard library only, like this module

    folders = ", then ".join(str(d) for d in SCENARIO_DIRS)
    sim.add_argument(
        "scenario",
        help="scenario TOML file, or a name (figure8, spiral, random_walk) looked up in ./scenarios, then "
        f"{folders} (the source tree's scenarios/ and the installed share folder)".replace("%", "%%"),
    )
    _add_run_options(sim)
    sim.set_defaults(handler=run_simulate)

    demo = subparsers.add_parser("demo", help="a short run of the default scenario, with figures")
    demo.add_argument("--out", type=Path, default=Path("runs/demo"), help="output folder (default runs/demo)")
    demo.add_argument("--method", default=None, help=method_help("the scenario's planner.method"))
    demo.add_argument("--steps", type=int, default=150, help="number of steps, >= 1 (default 150)")
    demo.set_defaults(handler=run_demo)

    keys = subparsers.add_parser("scenario-keys", help="list every scenario key with its unit and default")
    keys.add_argument("--markdown", action="store_true", help="print docs/scenarios.md")
    keys.set_defaults(handler=run_scenario_keys)


#: Files a simulate run writes besides summary.json (removed by --overwrite).
RUN_FILES = ("run_*.csv", "top_view_*.png", "error_and_covariance.png", "altitude_*.png", "visibility_*.png")


def _add_run_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--method", default=None, help=method_help("the scenario's planner.method"))
    parser.add_argument("--runs", type=int, default=1, help="number of runs; run k uses seed S + k (default 1)")
    parser.add_argument("--seed", type=seed, default=0, help="seed S of the first run, >= 0 (default 0)")
    parser.add_argument("--steps", type=int, default=None, help="steps per run (default: the scenario's)")
    parser.add_argument("--out", type=Path, default=None, help="output folder (default runs/<scenario>_<method>)")
    parser.add_argument(
        "--overwrite",
        action="store_true",
        help="replace an earlier run in the output folder (its summary.json, run_*.csv and figures); "
        "without it such a folder is refused (default off)",
    )
    parser.add_argument(
        "--plot",
        action="store_true",
        help="write figures (top view, error and covariance over time, altitudes, what each camera saw)",
    )
    quiet_option(parser)
    parser.add_argument(
        "--via-zenoh",
        type=endpoint,
        default=None,
        metavar="ENDPOINT",
        help="plan through a running `occtrack serve planner` at ENDPOINT (e.g. tcp/127.0.0.1:7447) instead of "
        "in-process; same results for the same seed (docs/protocol.md)",
    )
    team = parser.add_argument_group(
        "decentralised planning (--method decentralised: each quadrotor plans its own controls; docs/planner.md)"
    )
    team.add_argument(
        "--rounds",
        default=None,
        metavar="K",
        help="best-response rounds per MPC step, >= 1 (default: the scenario's planner.rounds)",
    )
    team.add_argument(
        "--plan-loss",
        default=None,
        metavar="P",
        help="probability in [0, 1] that a plan announced to a teammate is lost (default: planner.plan_loss)",
    )
    team.add_argument(
        "--plan-delay",
        default=None,
        metavar="STEPS",
        help="steps, >= 0, before an announced plan reaches the teammates (default: planner.plan_delay)",
    )
    team.add_argument(
        "--best-response-iterations",
        default=None,
        metavar="N",
        help="most SQP iterations of one best response, >= 0; 0: the SQP's own limit (default: "
        "planner.best_response_iterations)",
    )
    team.add_argument(
        "--agents",
        default=None,
        metavar="TEAM",
        help="with --via-zenoh: the quadrotors are planned by `occtrack serve agent --team TEAM --quad I` "
        "processes, one per quadrotor, instead of a planning service (docs/protocol.md)",
    )
    viz = parser.add_argument_group(
        "recording and live view (docs/visualisation.md; needs the viz extra: pip install 'occtrack[viz]')"
    )
    viz.add_argument(
        "--record",
        type=Path,
        default=None,
        metavar="FILE.mcap",
        help="record the runs for Foxglove: FILE.mcap, or FILE_<seed>.mcap for each run when --runs > 1 "
        "(default: no recording); an existing file is refused unless --overwrite-record",
    )
    viz.add_argument("--overwrite-record", action="store_true", help="replace existing --record files")
    viz.add_argument(
        "--live", action="store_true", help="serve the runs live to Foxglove (WebSocket on 127.0.0.1, see --port)"
    )
    viz.add_argument("--port", type=int, default=8765, help="port of --live (default 8765; 0: any free port)")
    viz.add_argument("--realtime", action="store_true", help="pace the runs to their simulated time (for --live)")


def run_simulate(args: argparse.Namespace) -> int:
    from occtrack.errors import InputError
    from occtrack.scenario import load_scenario

    if args.runs < 1:
        raise InputError(f"--runs: must be >= 1, got {args.runs}")
    if args.steps is not None and args.steps < 1:
        raise InputError(f"--steps: must be >= 1, got {args.steps}")
    viz = _viz_settings(args)
    scenario = load_scenario(args.scenario)
    method = args.method or scenario.planner.method
    scenario = with_team_options(scenario, method, args)
    if args.agents is not None and args.via_zenoh is None:
        raise InputError("--agents: only with --via-zenoh ENDPOINT (the router the agents are connected to)")
    if args.agents is not None and method != "decentralised":
        raise InputError(f"--agents: only with --method decentralised (method is {method!r})")
    out = args.out or Path("runs") / f"{scenario.name}_{method}"
    summary = simulate_runs(
        scenario,
        method,
        args.runs,
        args.seed,
        args.steps,
        out,
        args.plot,
        args.quiet,
        via_zenoh=args.via_zenoh,
        overwrite=args.overwrite,
        viz=viz,
        agents=args.agents,
    )
    print(
        f"{scenario.name} / {method}: {args.runs} run(s), mean error {summary['mean_error_m']:.4f} m "
        f"(std {summary['mean_error_m_std']:.4f}), max error {summary['max_error_m']:.4f} m "
        f"(std {summary['max_error_m_std']:.4f}), step {summary['step_ms_median']:.2f} ms; wrote {out}/summary.json"
    )
    return 0


#: The options of decentralised planning: (option, ``[planner]`` key, type, lowest, highest).
TEAM_OPTIONS = (
    ("--rounds", "rounds", int, 1, 100),
    ("--plan-loss", "plan_loss", float, 0.0, 1.0),
    ("--plan-delay", "plan_delay", int, 0, 1000),
    ("--best-response-iterations", "best_response_iterations", int, 0, 1000),
)


def with_team_options(scenario, method: str, args: argparse.Namespace):
    """``scenario`` with the given options of :data:`TEAM_OPTIONS` in its ``[planner]`` table;
    an :class:`InputError` naming the option for a bad value or another method."""
    import dataclasses
    import math

    from occtrack.errors import InputError

    changes = {}
    for option, key, kind, low, high in TEAM_OPTIONS:
        text = getattr(args, key)
        if text is None:
            continue
        if method != "decentralised":
            raise InputError(f"{option}: only with --method decentralised (method is {method!r})")
        try:
            value = kind(text)
        except ValueError:
            noun = "an integer" if kind is int else "a number"
            raise InputError(f"{option}: expected {noun}, got {text!r}") from None
        if not (math.isfinite(value) and low <= value <= high):
            raise InputError(f"{option}: must be in [{low}, {high}], got {text}")
        changes[key] = value
    if not changes:
        return scenario
    return scenario.replace(planner=dataclasses.replace(scenario.planner, **changes))


def _viz_settings(args: argparse.Namespace):
    """The --record/--live settings, checked before any work; ``None`` when neither is asked for."""
    from occtrack.errors import InputError

    if args.record is None and not args.live:
        for flag, given in (("--overwrite-record", args.overwrite_record), ("--realtime", args.realtime)):
            if given:
                raise InputError(f"{flag}: only with --record or --live")
        return None
    if not 0 <= args.port <= 65535:
        raise InputError(f"--port: must be 0 to 65535, got {args.port}")
    from occtrack.recording.available import require_viz

    require_viz("--record" if args.record is not None else "--live")
    from occtrack.recording.session import VizSettings
    from occtrack.recording.sink import LiveSettings, check_record_path, run_record_path

    if args.record is not None:
        for k in range(args.runs):
            check_record_path(run_record_path(args.record, args.seed + k, args.runs), args.overwrite_record)
    live = LiveSettings(port=args.port) if args.live else None
    return VizSettings(record=args.record, overwrite=args.overwrite_record, live=live, realtime=args.realtime)


def simulate_runs(
    scenario,
    method: str,
    runs: int,
    seed: int,
    steps,
    out: Path,
    plot: bool,
    quiet: bool = False,
    via_zenoh: str | None = None,
    overwrite: bool = False,
    viz=None,
    agents: str | None = None,
) -> dict:
    """Run and record ``runs`` simulations; returns the summary written to ``out/summary.json``.
    With ``via_zenoh`` (an endpoint), plan through the planning service there (the planner
    transport ``zenoh`` of the entry-point group ``occtrack.planner_transports``). With ``viz``
    (:class:`occtrack.recording.session.VizSettings`), record the runs to MCAP and/or serve them live.
    With ``agents`` (a team name, with ``via_zenoh``), the quadrotors are planned by that team's agent
    processes (``occtrack serve agent``)."""
    from tqdm import tqdm

    from occtrack.errors import InputError, RemotePlanningError
    from occtrack.metrics import run_metrics, summarize
    from occtrack.models import TeamModel
    from occtrack.outputs import prepare_output_folder
    from occtrack.plugins import PLANNER_TRANSPORTS, load
    from occtrack.sim.planner_registry import make_planner
    from occtrack.sim.run import planner_rng, simulate
    from occtrack.sim.runlog import write_run_csv, write_summary

    model = TeamModel.from_scenario(scenario)
    make_planner(method, scenario, model, planner_rng(seed))  # reject an unknown name before any work
    remote_planner = None if via_zenoh is None else load(PLANNER_TRANSPORTS, "zenoh")
    steps = scenario.steps if steps is None else steps
    prepare_output_folder(out, "--out", overwrite, RUN_FILES)
    logs, per_run = [], []
    session = contextlib.nullcontext()
    if viz is not None:
        from occtrack.recording.session import TeamSession

        session = TeamSession(scenario, viz, runs)
    with (
        session,
        tqdm(total=runs * steps, desc=f"{scenario.name}/{method}", unit="step", disable=quiet, file=sys.stderr) as bar,
    ):
        for k in range(runs):
            run_seed = seed + k
            observing = contextlib.nullcontext() if viz is None else session.run(run_seed)
            with observing as observer:
                if via_zenoh is None:
                    planner = make_planner(method, scenario, model, planner_rng(run_seed))
                    log = simulate(scenario, planner, run_seed, steps, lambda _: bar.update(), observer)
                else:
                    try:
                        extra = {} if agents is None else {"agents": agents}
                        with remote_planner(via_zenoh, method, scenario, seed=run_seed, **extra) as planner:
                            log = simulate(scenario, planner, run_seed, steps, lambda _: bar.update(), observer)
                    except (ConnectionError, RemotePlanningError) as exc:
                        raise InputError(f"--via-zenoh {via_zenoh}: {exc}") from None
            write_run_csv(log, out / f"run_{run_seed}.csv")
            metrics = run_metrics(log)
            per_run.append(metrics)
            logs.append(log)
            bar.write(
                f"run {k} seed {run_seed}: mean error {metrics['mean_error_m']:.4f} m, max error "
                f"{metrics['max_error_m']:.4f} m, mean tr(Sigma_target) {metrics['mean_target_cov_trace']:.3g} m^2, "
                f"step {metrics['step_ms_median']:.2f} ms"
            )
    summary = {"scenario": scenario.name, "method": method, "runs": per_run, **summarize(per_run)}
    if plot:
        from occtrack.plots import plot_time_series, plot_top_view
        from occtrack.plots_timeline import plot_altitude, plot_visibility_timeline

        first = logs[0]
        figures = [str(plot_top_view(first, scenario, out / f"top_view_{first.seed}.png"))]
        figures.append(str(plot_time_series(logs, out / "error_and_covariance.png", f"{scenario.name} / {method}")))
        figures.append(str(plot_altitude(first, scenario, out / f"altitude_{first.seed}.png")))
        figures.append(str(plot_visibility_timeline(first, out / f"visibility_{first.seed}.png")))
        summary["figures"] = figures
    write_summary(out / "summary.json", summary)
    return summary


def run_demo(args: argparse.Namespace) -> int:
    import json

    from occtrack.errors import InputError
    from occtrack.scenario import load_scenario

    if args.steps < 1:
        raise InputError(f"--steps: must be >= 1, got {args.steps}")
    scenario = load_scenario("figure8")
    method = args.method or scenario.planner.method
    # The demo replaces its own previous output (it is run again and again).
    summary = simulate_runs(scenario, method, 1, 0, args.steps, args.out, plot=True, overwrite=True)
    print(json.dumps({k: v for k, v in summary.items() if k != "runs"}, indent=2))
    print(f"figures: {', '.join(summary['figures'])}")
    return 0


def run_scenario_keys(args: argparse.Namespace) -> int:
    from occtrack.scenario import scenario_keys

    rows = scenario_keys()
    if args.markdown:
        print(scenario_keys_markdown(rows), end="")
        return 0
    width = max(len(r[0]) for r in rows)
    for key, default, unit, doc in rows:
        print(f"{key:<{width}}  {default:<12} {unit:<8} {doc}")
    return 0


def scenario_keys_markdown(rows) -> str:
    lines = [
        "# Scenario keys",
        "",
        "Generated by `occtrack scenario-keys --markdown` from the settings classes of",
        "`occtrack/scenario.py`. Every key is optional; unknown keys and out-of-range values are",
        "rejected with an error that names the key. The `trajectory` table takes the keys of its `kind`.",
        "",
        "| key | default | unit | meaning |",
        "| --- | --- | --- | --- |",
    ]
    lines += [f"| `{key}` | `{default}` | {unit} | {doc} |" for key, default, unit, doc in rows]
    return "\n".join(lines) + "\n"

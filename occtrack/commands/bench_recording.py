"""``occtrack bench recording``: what ``simulate --record`` costs per step (issue 14: at most 10 %)."""

from __future__ import annotations

import argparse

from occtrack.commands.groups import bench_targets, seed
from occtrack.commands.planner_help import method_help


def register(subparsers) -> None:
    bench = bench_targets(subparsers).add_parser(
        "recording",
        help="time of recording a simulation step to MCAP against the step itself",
        description="Run one simulation with --record into a temporary file and time the recorder's share of "
        "every step (scene, transforms, ROS 2 messages, metrics, MCAP writing and compression).",
    )
    bench.add_argument("scenario", nargs="?", default="figure8", help="scenario (default figure8)")
    bench.add_argument("--method", default=None, help=method_help("the scenario's, ours for figure8"))
    bench.add_argument("--steps", type=int, default=200, help="steps (default 200)")
    bench.add_argument("--seed", type=seed, default=0, help="seed, >= 0 (default 0)")
    bench.set_defaults(handler=run_bench_recording)


def run_bench_recording(args: argparse.Namespace) -> int:
    import tempfile
    import time
    from pathlib import Path

    import numpy as np

    from occtrack.errors import InputError
    from occtrack.models import TeamModel
    from occtrack.recording.available import require_viz
    from occtrack.scenario import load_scenario
    from occtrack.sim.planner_registry import make_planner
    from occtrack.sim.run import planner_rng, simulate

    if args.steps < 1:
        raise InputError(f"--steps: must be >= 1, got {args.steps}")
    require_viz("bench recording")
    from occtrack.recording import topics
    from occtrack.recording.sink import Sink
    from occtrack.recording.team import TeamRecorder

    scenario = load_scenario(args.scenario)
    method = args.method or scenario.planner.method
    planner = make_planner(method, scenario, TeamModel.from_scenario(scenario), planner_rng(args.seed))
    recorded = np.zeros(args.steps + 1)
    ends = np.zeros(args.steps + 1)
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "bench.mcap"
        started = time.perf_counter()
        sink = Sink(metrics_schema=topics.TEAM_METRICS_SCHEMA)
        sink.start_recording(path)
        setup = time.perf_counter() - started
        recorder = TeamRecorder(scenario, sink)

        def observe(log, k, plan) -> None:
            started = time.perf_counter()
            recorder(log, k, plan)
            recorded[k] = time.perf_counter() - started

        def on_step(k: int) -> None:
            ends[k + 1] = time.perf_counter()

        ends[0] = time.perf_counter()
        simulate(scenario, planner, args.seed, args.steps, on_step, observe)
        started = time.perf_counter()
        sink.close()
        closing = time.perf_counter() - started
        size = path.stat().st_size
    step = np.diff(ends) - recorded[:-1]  # one step's wall time without its recording
    share = (recorded.sum() + closing) / step.sum()  # per step; the one-time setup is printed apart
    print(f"{scenario.name} / {method}, {args.steps} steps, seed {args.seed}")
    print(
        f"simulation step (without recording): median {np.median(step) * 1e3:.2f} ms, mean {step.mean() * 1e3:.2f} ms"
    )
    print(f"recording one step: median {np.median(recorded) * 1e3:.3f} ms, mean {recorded.mean() * 1e3:.3f} ms")
    print("slowest recorded steps (ms):", " ".join(f"{v * 1e3:.1f}" for v in np.sort(recorded)[-5:]))
    print(f"once per command: opening the file and preparing the ROS 2 serialisers {setup * 1e3:.0f} ms")
    print(
        f"closing the file: {closing * 1e3:.2f} ms; file {size / 1e3:.0f} kB "
        f"({size / (args.steps + 1) / 1e3:.1f} kB per step)"
    )
    print(f"recording / simulation time: {share * 100:.1f} % (target: at most 10 %)")
    return 0

"""``occtrack bench service``: round trip of ``plan`` over loopback against the in-process
planner, and throughput with many teams at once (a benchmark that prints, not a test).

Everything runs in this process: a :class:`~server.planner_service.PlannerService` on a free
loopback port (peer, scouting off) and :class:`~server.client.PlannerClient` sessions
connected to it, so the round trip includes JSON encoding and validation on both sides, the
Zenoh query over TCP loopback, the service's queue and worker thread, and the reply.
"""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path

import numpy as np


def _percentiles(values_ms: list[float]) -> dict[str, float]:
    a = np.asarray(values_ms, dtype=float)
    return {"median_ms": float(np.median(a)), "p99_ms": float(np.percentile(a, 99)), "mean_ms": float(a.mean())}


def _requests(count: int, method: str):
    from server.schema import PlanRequest
    from server.testing import sample_belief

    beliefs = [sample_belief(3, seed) for seed in range(min(count, 50))]
    return [PlanRequest.from_belief(*beliefs[i % len(beliefs)], t=0.1 * i, method=method) for i in range(count)]


def round_trip(method: str, count: int) -> dict:
    """Median / p99 of ``count`` plan round trips and of the in-process planner on the same requests."""
    from occtrack.models import TeamModel
    from server.client import PlannerClient
    from server.testing import running_service
    from solvers import make_planner

    requests = _requests(count, method)
    scenario = requests[0].build_scenario()
    planner = make_planner(method, scenario, TeamModel.from_scenario(scenario), np.random.default_rng(0))
    local = []
    for request in requests:
        started = time.perf_counter()
        planner.plan(request.mean, np.array(request.cov), request.t)
        local.append((time.perf_counter() - started) * 1e3)
    remote = []
    with running_service() as (service, endpoint), PlannerClient("bench", endpoint) as client:
        client.plan(requests[0], timeout=30.0)  # warm-up: builds the team's planner
        for request in requests:
            started = time.perf_counter()
            client.plan(request, timeout=30.0)
            remote.append((time.perf_counter() - started) * 1e3)
    result = {
        "method": method,
        "requests": count,
        "in_process": _percentiles(local),
        "round_trip": _percentiles(remote),
    }
    result["overhead_median_ms"] = result["round_trip"]["median_ms"] - result["in_process"]["median_ms"]
    return result


def throughput(method: str, teams: int, seconds: float) -> dict:
    """Plan replies per second with ``teams`` clients (one team each) querying back to back."""
    from server.client import PlannerClient
    from server.planner_service import ServiceSettings
    from server.testing import running_service

    requests = _requests(20, method)
    counts = [0] * teams
    latencies: list[list[float]] = [[] for _ in range(teams)]
    failures: list[str] = []
    start = threading.Barrier(teams + 1, timeout=30.0)

    def worker(k: int, endpoint: str, stop_at: list[float]) -> None:
        try:
            with PlannerClient(f"team{k}", endpoint) as client:
                client.plan(requests[0], timeout=30.0)
                start.wait()
                i = 0
                while time.monotonic() < stop_at[0]:
                    started = time.perf_counter()
                    client.plan(requests[i % len(requests)], timeout=30.0)
                    latencies[k].append((time.perf_counter() - started) * 1e3)
                    counts[k] += 1
                    i += 1
        except Exception as exc:  # reported, never hangs the benchmark
            failures.append(f"team{k}: {type(exc).__name__}: {exc}")
            try:
                start.abort()
            except Exception:
                pass

    with running_service(ServiceSettings(max_teams=max(64, teams))) as (service, endpoint):
        stop_at = [float("inf")]
        threads = [threading.Thread(target=worker, args=(k, endpoint, stop_at), daemon=True) for k in range(teams)]
        for thread in threads:
            thread.start()
        try:
            start.wait()
        except threading.BrokenBarrierError:
            pass
        began = time.monotonic()
        stop_at[0] = began + seconds
        for thread in threads:
            thread.join(seconds + 60.0)
        elapsed = time.monotonic() - began
    total = sum(counts)
    flat = [x for per in latencies for x in per] or [float("nan")]
    return {
        "method": method,
        "teams": teams,
        "seconds": elapsed,
        "replies": total,
        "replies_per_s": total / elapsed,
        "per_team_min": min(counts),
        "per_team_max": max(counts),
        "latency": _percentiles(flat),
        "failures": failures,
    }


def bench_service(
    method: str = "chain", requests: int = 500, teams: int = 10, seconds: float = 3.0, json_path: Path | None = None
) -> dict:
    rt = round_trip(method, requests)
    print(
        f"plan round trip over loopback ({method}, {requests} requests, 3 quads): median "
        f"{rt['round_trip']['median_ms']:.3f} ms, "
        f"p99 {rt['round_trip']['p99_ms']:.3f} ms",
        flush=True,
    )
    print(
        f"in-process planner, same requests:                median {rt['in_process']['median_ms']:.3f} ms, "
        f"p99 {rt['in_process']['p99_ms']:.3f} ms",
        flush=True,
    )
    print(f"overhead at the median: {rt['overhead_median_ms']:.3f} ms (goal: under 2 ms)", flush=True)
    tp = throughput(method, teams, seconds)
    print(
        f"throughput with {teams} teams at once: {tp['replies_per_s']:.0f} replies/s over {tp['seconds']:.1f} s "
        f"(per team {tp['per_team_min']}-{tp['per_team_max']} replies; round trip median "
        f"{tp['latency']['median_ms']:.2f} ms, "
        f"p99 {tp['latency']['p99_ms']:.2f} ms)",
        flush=True,
    )
    for failure in tp["failures"]:
        print(f"  failure: {failure}", flush=True)
    result = {"round_trip": rt, "throughput": tp}
    if json_path is not None:
        Path(json_path).write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
    return result

"""``occtrack bench service``: round trip of ``plan`` over loopback against the in-process
planner, and throughput with many teams at once (a benchmark that prints, not a test).

Everything runs in this process: a :class:`~server.planner_service.PlannerService` on a free
loopback port (peer, scouting off) and :class:`~server.client.PlannerClient` sessions
connected to it, so the round trip includes JSON encoding and validation on both sides, the
Zenoh query over TCP loopback, the service's queue and worker thread, and the reply.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import threading
import time
from pathlib import Path

import numpy as np


def _percentiles(values_ms: list[float]) -> dict[str, float]:
    a = np.asarray(values_ms, dtype=float)
    return {"median_ms": float(np.median(a)), "p99_ms": float(np.percentile(a, 99)), "mean_ms": float(a.mean())}


def _requests(count: int, method: str, deadline_ms: float | None = None):
    from server.schema import PlanRequest
    from server.testing import sample_belief

    beliefs = [sample_belief(3, seed) for seed in range(min(count, 50))]
    return [
        PlanRequest.from_belief(*beliefs[i % len(beliefs)], t=0.1 * i, method=method, deadline_ms=deadline_ms)
        for i in range(count)
    ]


def lateness(outcomes: list[tuple[str, float]], deadline_ms: float) -> dict:
    """How the replies of requests with ``deadline_ms`` kept it: per outcome (``ok`` or an error
    code) the count, how many arrived after the deadline, and percentiles of the lateness
    (round trip minus deadline, ms; negative: in time)."""
    out: dict = {"deadline_ms": deadline_ms}
    for outcome in sorted({o for o, _ in outcomes}):
        late = np.asarray([ms - deadline_ms for o, ms in outcomes if o == outcome])
        out[outcome] = {
            "replies": int(late.size),
            "after_deadline": int((late > 0).sum()),
            "lateness_ms_median": float(np.median(late)),
            "lateness_ms_p99": float(np.percentile(late, 99)),
            "lateness_ms_max": float(late.max()),
        }
    return out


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


@contextlib.contextmanager
def service_process(max_teams: int, extra: tuple[str, ...] = (), ready_instances: int = 1, started=None):
    """``occtrack serve planner`` in a child process on a free loopback port (so that the
    clients here do not share its interpreter lock); yields its endpoint, stops it with SIGTERM.
    ``started``: a list the child's ``Popen`` is appended to."""
    import os
    import subprocess
    import sys

    from server.testing import loopback_endpoint, reap

    endpoint = loopback_endpoint()
    command = [
        sys.executable,
        "-m",
        "occtrack",
        "serve",
        "planner",
        "--listen",
        endpoint,
        "--max-teams",
        str(max_teams),
    ]
    if "--workers" not in extra:  # the figures are of one process unless the caller says otherwise
        command += ["--workers", "1"]
    child = subprocess.Popen(
        [*command, *extra], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, env=dict(os.environ)
    )
    if started is not None:
        started.append(child)
    try:
        line = child.stdout.readline()
        if "occtrack planner service" not in line:
            raise RuntimeError(f"the planner service did not start: {line.strip()!r}")
        _wait_for_instances(endpoint, line.rsplit("zid ", 1)[-1].split())
        yield endpoint
    finally:
        if child.poll() is None:
            child.terminate()
            try:
                child.wait(timeout=20.0)
            except subprocess.TimeoutExpired:
                pass
        reap(child)


def _wait_for_instances(endpoint: str, zids: list[str], timeout: float = 30.0) -> None:
    """Until every instance (worker) reports all of them live: their shares are settled."""
    from server.config import client_settings, open_session

    if len(zids) < 2:
        return
    deadline = time.monotonic() + timeout
    with open_session(client_settings(endpoint)) as session:
        while time.monotonic() < deadline:
            views = []
            for zid in zids:
                for reply in session.get(f"occtrack/@planner/{zid}/status", timeout=2.0):
                    if reply.ok is not None:
                        views.append(json.loads(reply.ok.payload.to_bytes())["instances"])
            if len(views) == len(zids) and all(view == sorted(zids) for view in views):
                return
            time.sleep(0.05)
    raise RuntimeError(f"the workers {zids} did not see each other within {timeout:g} s")


def throughput_row(tp: dict) -> dict:
    """The JSON row keys of one :func:`throughput` measurement: ``plans_per_s``,
    ``latency_ms_median``, ``latency_ms_p99``, ``seconds``, ``failures``."""
    return {
        "plans_per_s": tp["replies_per_s"],
        "latency_ms_median": tp["latency"]["median_ms"],
        "latency_ms_p99": tp["latency"]["p99_ms"],
        "seconds": tp["seconds"],
        "failures": tp["failures"],
    }


def throughput(
    method: str,
    teams: int,
    seconds: float,
    deadline_ms: float | None = None,
    in_process: bool = True,
    endpoint: str | None = None,
    names: list[str] | None = None,
) -> dict:
    """Plan replies per second with ``teams`` clients (one team each, named ``names`` or
    ``team<k>``) querying back to back; with ``deadline_ms``, every request carries it and
    :func:`lateness` says how it was kept."""
    from server.client import PlannerClient, ServiceError
    from server.planner_service import ServiceSettings
    from server.testing import running_service

    requests = _requests(20, method, deadline_ms)
    counts = [0] * teams
    latencies: list[list[float]] = [[] for _ in range(teams)]
    outcomes: list[tuple[str, float]] = []
    failures: list[str] = []
    start = threading.Barrier(teams + 1, timeout=30.0)

    def worker(k: int, endpoint: str, stop_at: list[float]) -> None:
        try:
            with PlannerClient(names[k] if names else f"team{k}", endpoint) as client:
                client.plan(dataclasses.replace(requests[0], deadline_ms=None), timeout=30.0)  # builds the planner
                start.wait()
                i = 0
                while time.monotonic() < stop_at[0]:
                    started = time.perf_counter()
                    try:
                        client.plan(requests[i % len(requests)], timeout=30.0)
                        outcome = "ok"
                    except ServiceError as exc:
                        if deadline_ms is None:
                            raise
                        outcome = exc.code
                    elapsed_ms = (time.perf_counter() - started) * 1e3
                    outcomes.append((outcome, elapsed_ms))
                    if outcome == "ok":
                        latencies[k].append(elapsed_ms)
                        counts[k] += 1
                    i += 1
        except Exception as exc:  # reported, never hangs the benchmark
            failures.append(f"team{k}: {type(exc).__name__}: {exc}")
            try:
                start.abort()
            except Exception:
                pass

    service = None
    with contextlib.ExitStack() as stack:
        if endpoint is not None:
            pass  # a service already running there
        elif in_process:
            service, endpoint = stack.enter_context(running_service(ServiceSettings(max_teams=max(64, teams))))
        else:
            endpoint = stack.enter_context(service_process(max(64, teams)))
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
    extra = {} if deadline_ms is None else {"deadline": lateness(outcomes, deadline_ms)}
    if deadline_ms is not None and service is not None:  # the same, measured where the answers leave
        sent = [(outcome, ms + deadline_ms) for outcome, ms in service.stats.lateness_ms]
        extra["deadline_at_service"] = lateness(sent, deadline_ms)
    return extra | {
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


def bench_workers(
    method: str, workers: list[int], teams: list[int], seconds: float, json_path: Path | None, record: bool = False
) -> list:
    """Plans/s and latency against the number of teams for each worker count (``--workers``):
    ``occtrack serve planner --workers W`` in a child process, ``teams`` clients here; with
    ``record``, each worker count also with ``--record`` (rows ``record`` false, then true; the
    bytes written in ``record_bytes``)."""
    import tempfile

    rows = []
    for w in workers:
        for recording in (False, True) if record else (False,):
            with tempfile.TemporaryDirectory(prefix="occtrack-bench-") as folder:
                extra = ("--workers", str(w)) + (("--record", str(Path(folder) / "bench.mcap")) if recording else ())
                measured, started = [], []
                with service_process(max(64, max(teams)), extra, started=started) as endpoint:
                    pids = [started[0].pid, *_children(started[0].pid)]  # the service and its recording process
                    for k in teams:
                        before = [_cpu_s(pid) for pid in pids]
                        tp = throughput(method, k, seconds, endpoint=endpoint)
                        _settle(pids[1:])  # the recording process (nice 10) catches up after the run
                        tp["cpu_s"] = [_cpu_s(pid) - b for pid, b in zip(pids, before, strict=True)]
                        measured.append((k, tp))
                size = sum(f.stat().st_size for f in Path(folder).glob("*.mcap"))  # finished by the SIGTERM
            for k, tp in measured:
                row = {"method": method, "workers": w, "teams": k, **throughput_row(tp), "replies": tp["replies"]} | (
                    {"record": recording} if record else {}
                )
                per_plan = [1e3 * cpu / max(tp["replies"], 1) for cpu in tp["cpu_s"]]
                if w == 1:  # the CPU time of the service process (and of its recording process) per plan
                    row |= {"service_cpu_ms_per_plan": per_plan[0]}
                    row |= {"recording_cpu_ms_per_plan": per_plan[1]} if recording else {}
                rows.append(row)
                cpu = (
                    ""
                    if w != 1
                    else f", service CPU {per_plan[0]:.2f} ms/plan"
                    + (f" + recording process {per_plan[1]:.2f} ms/plan" if recording else "")
                )
                print(
                    f"{method}, {w} worker(s), {k} team(s){', --record' if recording else ''}: "
                    f"{row['plans_per_s']:.0f} plans/s, latency median "
                    f"{row['latency_ms_median']:.1f} ms, p99 {row['latency_ms_p99']:.1f} ms{cpu}"
                    + (f"; failures: {tp['failures'][:2]}" if tp["failures"] else ""),
                    flush=True,
                )
            if recording:
                plans = sum(tp["replies"] for _, tp in measured)
                rows[-1]["record_bytes"] = size
                print(f"  recorded {size / 1e6:.2f} MB, {size / max(plans, 1) / 1e3:.2f} kB per plan", flush=True)
    if json_path is not None:
        Path(json_path).write_text(json.dumps(rows, indent=2) + "\n", encoding="utf-8")
    return rows


def _children(pid: int) -> list[int]:
    try:
        return [int(p) for p in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    except OSError:
        return []


def _settle(pids: list[int], timeout_s: float = 60.0) -> None:
    """Until the CPU time of ``pids`` stops growing for 0.5 s (they have done their work)."""
    deadline = time.monotonic() + timeout_s
    last = [_cpu_s(pid) for pid in pids]
    while pids and time.monotonic() < deadline:
        time.sleep(0.5)
        now = [_cpu_s(pid) for pid in pids]
        if now == last:
            return
        last = now


def _cpu_s(pid: int) -> float:
    """User + system CPU seconds of process ``pid`` so far (Linux ``/proc``; NaN elsewhere)."""
    import os

    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return float("nan")


def bench_service(
    method: str = "chain",
    requests: int = 500,
    teams: int = 10,
    seconds: float = 3.0,
    json_path: Path | None = None,
    deadline_ms: float | None = None,
    in_process: bool = True,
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
    tp = throughput(method, teams, seconds, deadline_ms, in_process)
    where = "in this process" if in_process else "in a child process"
    print(
        f"throughput with {teams} teams at once (service {where}): {tp['replies_per_s']:.0f} replies/s over "
        f"{tp['seconds']:.1f} s "
        f"(per team {tp['per_team_min']}-{tp['per_team_max']} replies; round trip median "
        f"{tp['latency']['median_ms']:.2f} ms, "
        f"p99 {tp['latency']['p99_ms']:.2f} ms)",
        flush=True,
    )
    rows = [("client", tp.get("deadline", {})), ("service", tp.get("deadline_at_service", {}))]
    for where, (outcome, row) in ((w, item) for w, table in rows for item in table.items()):
        if outcome != "deadline_ms":
            print(
                f"  deadline {deadline_ms:g} ms at the {where}, {outcome}: {row['replies']} replies, "
                f"{row['after_deadline']} after "
                f"the deadline; lateness median {row['lateness_ms_median']:.2f} ms, "
                f"p99 {row['lateness_ms_p99']:.2f} ms, max {row['lateness_ms_max']:.2f} ms",
                flush=True,
            )
    for failure in tp["failures"]:
        print(f"  failure: {failure}", flush=True)
    result = {"round_trip": rt, "throughput": tp}
    if json_path is not None:
        Path(json_path).write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
    return result

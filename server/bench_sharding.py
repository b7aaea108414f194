"""``occtrack bench service --sharding-cost``: what the sharding's wildcard declarations cost.

Every instance on a prefix declares the wildcard queryable and subscribers and finalises,
without a reply, the queries of teams it does not own (``docs/protocol.md``, sharding). With
per-team declarations an instance would receive only its own teams' messages; the difference
is what a non-owner spends on the messages it drops and what the owner's clients wait for
the non-owner's finalisation (a default ``get`` completes when every queryable has finished).
Three set-ups behind one router (``occtrack serve router`` in a child process, instances as
``serve planner --workers 1 --mode client``), the same clients each time:

* ``one``: a single instance A;
* ``two_owner_a``: A and B, with team names whose owner is A: B only drops messages (the
  wildcard's whole cost, which per-team declarations would avoid);
* ``two_shared``: A and B sharing the teams by the rule (the set-up one uses for the load).
"""

from __future__ import annotations

import contextlib
import itertools
import json
import subprocess
import sys
import time
from pathlib import Path

from server.bench import _cpu_s, _wait_for_instances, throughput, throughput_row
from server.sharding import owner_of
from server.testing import loopback_endpoint, reap

SETUPS = ("one", "two_owner_a", "two_shared")


@contextlib.contextmanager
def _child(command: list[str], ready: str):
    child = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        line = child.stdout.readline()
        if ready not in line:
            raise RuntimeError(f"{command[3:5]} did not start: {line.strip()!r}")
        yield child, line
    finally:
        reap(child)


def _instance(hub: str, max_teams: int):
    command = [sys.executable, "-m", "occtrack", "serve", "planner", "--workers", "1", "--mode", "client"]
    return _child([*command, "--connect", hub, "--max-teams", str(max_teams)], "occtrack planner service")


def _names(setup: str, teams: int, owner: str | None, instances: list[str]) -> list[str]:
    """``teams`` fresh names ``<setup>-<k>``, or the first ones whose owner over ``instances`` is ``owner``."""
    candidates = (f"{setup}-{k}" for k in itertools.count())
    if owner is not None:
        candidates = (name for name in candidates if owner_of(name, instances) == owner)
    return list(itertools.islice(candidates, teams))


def _idle_cpu_s(pid: int, seconds: float = 1.0) -> float:
    """CPU seconds per second that process ``pid`` spends with nothing to serve."""
    before = _cpu_s(pid)
    time.sleep(seconds)
    return (_cpu_s(pid) - before) / seconds


def bench_sharding_cost(method: str, teams: int, seconds: float, json_path: Path | None) -> list[dict]:
    """The three set-ups of the module's doc, one row each (plans/s, latency, CPU per message)."""
    rows = []
    hub = loopback_endpoint()
    router = [sys.executable, "-m", "occtrack", "serve", "router", "--listen", hub]
    with _child(router, "occtrack router") as _, contextlib.ExitStack() as stack:
        a, line = stack.enter_context(_instance(hub, max(64, 2 * teams)))
        zid_a = line.rsplit("zid ", 1)[-1].strip()
        b = zid_b = None
        for setup in SETUPS:
            if setup != "one" and b is None:  # B joins once and stays for the shared set-up
                b, line_b = stack.enter_context(_instance(hub, max(64, 2 * teams)))
                zid_b = line_b.rsplit("zid ", 1)[-1].strip()
                _wait_for_instances(hub, [zid_a, zid_b])
            instances = [zid_a] if zid_b is None else [zid_a, zid_b]
            names = _names(setup, teams, zid_a if setup == "two_owner_a" else None, instances)
            idle_b = _idle_cpu_s(b.pid) if b is not None else 0.0
            pids = [a.pid] + ([b.pid] if b is not None else [])
            before = [_cpu_s(pid) for pid in pids]
            tp = throughput(method, teams, seconds, endpoint=hub, names=names)
            cpu = [_cpu_s(pid) - start for pid, start in zip(pids, before, strict=True)]
            owned_by_a = sum(owner_of(name, instances) == zid_a for name in names)
            row = {
                "setup": setup,
                "method": method,
                "teams": teams,
                "teams_owned_by_a": owned_by_a,
                **throughput_row(tp),
                "cpu_s": cpu,
            }
            if setup == "two_owner_a":  # B plans nothing: its CPU above idle is the dropping
                dropped = tp["replies"] + teams  # every query (and each client's first one)
                row["non_owner_cpu_us_per_dropped_query"] = 1e6 * max(0.0, cpu[1] - idle_b * tp["seconds"]) / dropped
                row["owner_cpu_ms_per_plan"] = 1e3 * cpu[0] / max(tp["replies"], 1)
            rows.append(row)
            extra = ""
            if "non_owner_cpu_us_per_dropped_query" in row:
                extra = (
                    f"; B drops every query at {row['non_owner_cpu_us_per_dropped_query']:.0f} us CPU each "
                    f"(A {row['owner_cpu_ms_per_plan']:.2f} ms per plan)"
                )
            print(
                f"{setup}: {method}, {teams} teams ({owned_by_a} owned by A): {row['plans_per_s']:.0f} plans/s, "
                f"latency median {row['latency_ms_median']:.2f} ms, p99 {row['latency_ms_p99']:.2f} ms{extra}"
                + (f"; failures: {tp['failures'][:2]}" if tp["failures"] else ""),
                flush=True,
            )
    if json_path is not None:
        Path(json_path).write_text(json.dumps(rows, indent=2) + "\n", encoding="utf-8")
    return rows

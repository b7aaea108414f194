"""``occtrack serve agent``: three agent processes on loopback behind a router, the simulator as a
client (``AgentTeamPlanner``); one agent is SIGKILLed in the middle of a step, the other two keep
tracking, and the killed agent, started again, rejoins (its commands arrive, its teammates plan
with its plans)."""

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from server.agent_client import AgentTeamPlanner
from server.agent_schema import AgentCommand, AgentPlan, decode_agent_command, decode_agent_plan
from server.config import client_settings, open_session
from server.errors import SchemaError
from server.keys import AgentLeaf, TeamLeaf, agent_key, agent_of, team_key
from server.testing import loopback_endpoint, reap, running_router, wait_for

ROOT = Path(__file__).resolve().parents[1]
TEAM = "agents1"
KILL_STEP, RESTART_STEP, STEPS = 8, 16, 26


def start_agent(endpoint, quad, log_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    command = [sys.executable, "-m", "occtrack", "serve", "agent", "--team", TEAM, "--quad", str(quad)]
    command += ["--connect", endpoint, "--round-timeout", "2000", "--log-level", "INFO"]
    with open(log_path, "a") as err:
        return subprocess.Popen(command, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=err)


def figure8():
    import dataclasses

    from occtrack.scenario import load_scenario

    scenario = load_scenario("figure8")
    return scenario.replace(planner=dataclasses.replace(scenario.planner, rounds=2))


def test_agents_keep_tracking_when_one_dies_and_it_rejoins(tmp_path):
    from occtrack.sim.run import simulate

    endpoint = loopback_endpoint()
    logs = {i: tmp_path / f"agent{i}.log" for i in range(3)}
    with running_router(endpoint):
        agents = {i: start_agent(endpoint, i, logs[i]) for i in range(3)}
        try:
            with open_session(client_settings(endpoint)) as watcher:
                seen_plans: list[tuple[float, int]] = []  # (t, round) of agent 1's plans
                heard = threading.Condition()

                def on_plan(sample):
                    plan = decode_agent_plan(sample.payload.to_bytes())
                    with heard:
                        seen_plans.append((plan.t, plan.round))
                        heard.notify_all()

                watch = watcher.declare_subscriber(agent_key("occtrack", TEAM, 1, AgentLeaf.PLAN), on_plan)
                scenario = figure8()
                with AgentTeamPlanner(endpoint, scenario, TEAM, seed=0, timeout=30.0, connect_timeout=90.0) as team:
                    answered, teammates, killed_at = [], [], []
                    plan_key = agent_key("occtrack", TEAM, 1, AgentLeaf.PLAN)
                    good = AgentPlan(0.0, 2, 0, np.zeros((2, 3)), np.zeros((2, 3))).encode()
                    bad_plans = [b'{"version": 1, "t": "x"}', b"\xff", good]  # the last: agent 2's on agent 1's key

                    def send_bad_messages():
                        # Mid-run, with every route in place: each is one log line, and the agents keep serving.
                        for payload in bad_plans:
                            watcher.put(plan_key, payload)

                    def kill_mid_step():
                        # agent 1 has announced its first round of KILL_STEP: the step is under way
                        t = KILL_STEP * scenario.dt
                        with heard:
                            assert heard.wait_for(lambda: (t, 0) in seen_plans, 60.0)
                        agents[1].send_signal(signal.SIGKILL)
                        killed_at.append(time.monotonic())

                    killer = threading.Thread(target=kill_mid_step)

                    def on_step(k):
                        t = k * scenario.dt
                        commands = team.last_commands()
                        answered.append({j for j, c in commands.items() if c.t == t})
                        teammates.append({j: c.teammates for j, c in commands.items() if c.t == t})
                        if k == 2:
                            send_bad_messages()
                        if k == KILL_STEP - 1:
                            killer.start()
                        if k == RESTART_STEP:
                            assert agents[1].wait(30.0) == -signal.SIGKILL
                            agents[1] = start_agent(endpoint, 1, logs[1])
                            assert team.wait_for_agents([1], 90.0), "restarted agent 1 never came back"

                    log = simulate(scenario, team, 0, STEPS, on_step)
                    killer.join(60.0)
                # A bad belief: sent once no other belief follows, since a belief that arrives while
                # an agent plans is replaced by the next one unparsed (latest wins; a loaded machine).
                watcher.put(team_key("occtrack", TEAM, TeamLeaf.BELIEF), b"not json")
                bad_belief_logged = wait_for(
                    lambda: all("bad belief dropped: not_json" in logs[i].read_text() for i in (0, 2)), 30.0
                )
                watch.undeclare()
            assert bad_belief_logged, [logs[i].read_text() for i in (0, 2)]
            assert killed_at, "agent 1 was never killed"
            # Before the kill every agent answers every step.
            assert all(a == {0, 1, 2} for a in answered[:KILL_STEP]), answered[:KILL_STEP]
            # Agent 1 dead: no command from it (its quadrotor hovers), the other two answer every step
            # and, once they know it is gone, assume it hovers.
            dead = range(KILL_STEP + 1, RESTART_STEP + 1)
            assert all(answered[k] == {0, 2} for k in dead), [answered[k] for k in dead]
            assert all(not log.controls[k, 1].any() for k in dead)
            assert all(teammates[k][j][1] is None for k in dead[2:] for j in (0, 2))
            # ... and keep tracking: planar error and target std stay small while it is gone.
            errors = np.linalg.norm(log.target_est[:, :2] - log.target_true[:, :2], axis=1)
            assert errors[KILL_STEP : RESTART_STEP + 2].max() < 0.25, errors
            stds = np.sqrt(np.trace(log.target_pos_cov, axis1=1, axis2=2) / 2)
            assert stds[KILL_STEP : RESTART_STEP + 2].max() < scenario.tracking.lost_std
            # Restarted: its commands arrive again, and its teammates plan with its plans.
            back = range(RESTART_STEP + 3, STEPS)
            assert all(answered[k] == {0, 1, 2} for k in back), [answered[k] for k in back]
            for k in back:
                for j in (0, 2):
                    used = teammates[k][j][1]
                    assert used is not None and used[0] >= (k - 1) * scenario.dt - 1e-9, (k, j, used)
                assert all(teammates[k][1][j] is not None for j in (0, 2)), (k, teammates[k][1])  # it hears them
            assert errors.max() < 0.25
            # The same team from the command line, after the bad belief (they still serve):
            # `simulate --via-zenoh ENDPOINT --agents TEAM`.
            from occtrack.cli import main

            out = tmp_path / "cli"
            argv = ["simulate", "figure8", "--method", "decentralised", "--rounds", "2", "--via-zenoh", endpoint]
            assert main([*argv, "--agents", TEAM, "--steps", "3", "--out", str(out), "--quiet"]) == 0
            rows = np.genfromtxt(out / "run_0.csv", delimiter=",", names=True)
            assert len(rows) == 3 and all(np.isfinite(rows[f"solve_ms_q{i}"]).all() for i in range(3))
            for i, sig in ((0, signal.SIGTERM), (1, signal.SIGTERM), (2, signal.SIGINT)):
                agents[i].send_signal(sig)
            for i in (0, 1, 2):
                assert agents[i].wait(60.0) == 0, logs[i].read_text()
        finally:
            for process in agents.values():
                reap(process)
    for i in (0, 2):
        text = logs[i].read_text()
        assert text.count("bad plan on occtrack/agents1/agent/1/plan dropped") == len(bad_plans), text
        assert "agent: is 2 on the key of agent 1" in text and text.count("bad belief dropped: not_json") == 1, text
    assert "occtrack agent stopped" in logs[2].read_text() and "plans heard" in logs[2].read_text()


def test_agent_messages_round_trip_and_refuse_bad_fields():
    plan = AgentPlan(1.5, 2, 1, np.array([[0.1, 0.0, -0.2], [0.0, 0.3, 0.0]]), np.zeros((2, 3)))
    back = decode_agent_plan(plan.encode())
    assert (back.t, back.agent, back.round) == (1.5, 2, 1)
    np.testing.assert_array_equal(back.controls, plan.controls)
    command = AgentCommand(
        0.2, 1, np.array([0.1, 0.0, 0.0]), np.zeros((2, 3)), np.ones((2, 3)), 2, "converged", 7, 3.5, ((0.2, 1), None)
    )
    again = decode_agent_command(command.encode())
    assert again.teammates == ((0.2, 1), None) and again.status == "converged" and again.rounds == 2
    obj = json.loads(plan.encode())
    for change, code in [
        ({"positions": [[0, 0, 0]]}, "wrong_dimension"),
        ({"round": -1}, "out_of_range"),
        ({"controls": [[0, 0]] * 2}, "wrong_dimension"),
        ({"extra": 1}, "unknown_field"),
        ({"agent": 64}, "out_of_range"),
    ]:
        with pytest.raises(SchemaError) as error:
            decode_agent_plan(json.dumps({**obj, **change}).encode())
        assert error.value.code == code, change
    assert agent_of("occtrack/t/agent/12/plan") == 12 and agent_of("p/t/alive/agent/3") == 3
    with pytest.raises(SchemaError):
        agent_of("occtrack/t/agent/x1/plan")


@pytest.mark.parametrize(
    "args, message",
    [
        (["serve", "agent", "--team", "t", "--quad", "-1"], "--quad: must be in [0, 63]"),
        (["serve", "agent", "--team", "t/x", "--quad", "0"], "--team:"),
        (["serve", "agent", "--team", "t", "--quad", "0", "--round-timeout", "0"], "--round-timeout:"),
        (["simulate", "figure8", "--method", "decentralised", "--agents", "t"], "--agents: only with --via-zenoh"),
        (["simulate", "figure8", "--via-zenoh", "tcp/127.0.0.1:9", "--agents", "t"], "--agents: only with --method"),
    ],
)
def test_bad_options_are_one_line_errors(args, message, capsys, tmp_path):
    from occtrack.cli import main

    argv = [*args, "--out", str(tmp_path / "out")] if args[0] == "simulate" else args
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert message in err.splitlines()[-1] and "Traceback" not in err, err
    assert not (tmp_path / "out").exists()

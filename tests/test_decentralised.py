"""Decentralised planning (issue 13): the plan exchange, the best-response rounds, the simulator's
per-agent columns and the command line."""

from __future__ import annotations

import csv
import dataclasses

import numpy as np
import pytest

from occtrack.belief import initial_covariance
from occtrack.cli import main
from occtrack.models import TeamModel
from occtrack.scenario import load_scenario, scenario_from_mapping
from occtrack.sim.run import simulate
from solvers import make_planner
from solvers.decentralised import DecentralisedOptions, DecentralisedPlanner, RoundOrder, Subproblem
from solvers.mpc import BeliefSpacePlanner, PlannerOptions
from solvers.plan_exchange import ExchangeSettings, PlanExchange, shifted
from solvers.problem import spec_from_scenario
from solvers.recovery import RecoveringPlanner


def _plan(value: float, h: int = 2) -> np.ndarray:
    return np.full((h, 3), value) + np.arange(h)[:, None] * 0.1


def test_shifted_drops_rows_and_holds_the_last():
    controls = np.arange(12.0).reshape(4, 3)
    np.testing.assert_array_equal(shifted(controls, 0), controls)
    np.testing.assert_array_equal(shifted(controls, 1), controls[[1, 2, 3, 3]])
    np.testing.assert_array_equal(shifted(controls, 3), controls[[3, 3, 3, 3]])
    np.testing.assert_array_equal(shifted(controls, 9), controls[[3, 3, 3, 3]])


def test_exchange_without_loss_delivers_at_once_and_keeps_the_newest():
    exchange = PlanExchange(3, 2, ExchangeSettings(), np.random.default_rng(1))
    np.testing.assert_array_equal(exchange.assumed(1, 0, 0), np.zeros((2, 3)))  # never heard: hover
    exchange.announce(0, 0, 0, _plan(0.5))
    exchange.announce(0, 0, 1, _plan(0.2))
    for receiver in (1, 2):
        assert exchange.heard(receiver, 0).round == 1
        np.testing.assert_array_equal(exchange.assumed(receiver, 0, 0), _plan(0.2))
        # One step later the same plan, shifted by one step.
        np.testing.assert_array_equal(exchange.assumed(receiver, 0, 1), _plan(0.2)[[1, 1]])
    assert exchange.heard(0, 0) is None  # nobody receives its own plan
    assert (exchange.sent, exchange.lost) == (4, 0)


def test_exchange_delay_hands_plans_over_exactly_delay_steps_later():
    exchange = PlanExchange(2, 2, ExchangeSettings(delay=3), np.random.default_rng(2))
    exchange.announce(1, 5, 0, _plan(0.7))
    for step in (5, 6, 7):
        exchange.deliver(step)
        assert exchange.heard(0, 1) is None
    exchange.deliver(8)
    assert exchange.heard(0, 1).step == 5
    np.testing.assert_array_equal(exchange.assumed(0, 1, 8), _plan(0.7)[[1, 1]])
    # A late, older plan does not replace a newer one.
    exchange._keep(0, exchange.heard(0, 1).__class__(1, 4, 0, _plan(0.1)))
    assert exchange.heard(0, 1).step == 5


def test_losses_follow_their_probability_and_are_nested_across_probabilities():
    lost = {}
    for loss in (0.0, 0.1, 0.3, 1.0):
        exchange = PlanExchange(4, 2, ExchangeSettings(loss=loss), np.random.default_rng(7))
        record = []
        for step in range(500):
            for sender in range(4):
                before = exchange.lost
                exchange.announce(sender, step, 0, _plan(0.0))
                record.append(exchange.lost - before)
        lost[loss] = np.array(record)
        # 6000 deliveries: the binomial std of the lost share at 0.3 is 0.006.
        assert abs(exchange.lost / exchange.sent - loss) < 0.03
    assert lost[0.0].sum() == 0 and lost[1.0].sum() == 3 * len(lost[1.0])
    assert np.all(lost[0.1] <= lost[0.3])  # the same draws, a higher threshold


def test_exchange_rejects_bad_settings():
    with pytest.raises(ValueError, match="plan_loss"):
        ExchangeSettings(loss=1.5)
    with pytest.raises(ValueError, match="plan_delay"):
        ExchangeSettings(delay=-1)
    with pytest.raises(ValueError, match="rounds"):
        DecentralisedOptions(rounds=0)


def _small(n: int = 2, steps: int = 10):
    scenario = scenario_from_mapping({"steps": steps, "quadrotors": {"count": n, "initial_positions": []}})
    model = TeamModel.from_scenario(scenario)
    mean = np.zeros(model.layout.dim)
    mean[model.layout.quads] = np.asarray(scenario.quadrotors.start_positions(), float).ravel()
    mean[model.layout.target] = [0.3, 0.1, 0.5, 0.2]
    return scenario, spec_from_scenario(scenario), mean, initial_covariance(model, scenario)


def _decentralised(spec, seed: int = 0, **options) -> DecentralisedPlanner:
    return DecentralisedPlanner(
        "decentralised",
        spec,
        1.0,
        5.0,
        0.0,
        PlannerOptions(margin_time=0.25),
        DecentralisedOptions(**options),
        np.random.default_rng(seed),
    )


def test_gauss_seidel_rounds_never_raise_the_joint_cost_in_closed_loop():
    scenario, spec, _, _ = _small(3, steps=8)
    planner = _decentralised(spec, rounds=4, record_rounds=True)
    seen = []

    def observer(log, k, plan):
        if plan is not None:
            costs = np.array(planner.round_costs)
            seen.append(costs)
            assert len(costs) == 5
            assert np.all(np.diff(costs) <= 1e-9 * np.abs(costs[:-1])), costs
            assert plan.stats.cost == pytest.approx(costs[-1])

    simulate(scenario, planner, 3, observer=observer)
    assert len(seen) == 8
    assert any(costs[-1] < costs[0] for costs in seen)  # the rounds do something


def test_converged_best_responses_reach_the_centralised_optimum():
    _, spec, mean, cov = _small(2)
    centralised = BeliefSpacePlanner("ours", spec, 1.0, 5.0, 0.0, PlannerOptions(margin_time=0.25))
    reference = centralised.plan(mean, cov, 0.0).stats.cost
    planner = _decentralised(spec, rounds=30, record_rounds=True)
    plan = planner.plan(mean, cov, 0.0)
    # Block-coordinate descent from the same (zero) start: at its fixed point within the SQP's
    # own stopping tolerance (1e-5 relative decrease) of the centralised optimum.
    assert abs(plan.stats.cost - reference) <= 1e-4 * abs(reference)
    assert planner.round_costs[0] > reference * (1 + 1e-3)  # the start was not already optimal
    assert np.all(np.abs(plan.controls) <= 1.0)


def test_fixing_teammates_by_bounds_gives_the_same_best_responses():
    _, spec, mean, cov = _small(2)
    embedded = _decentralised(spec, rounds=2).plan(mean, cov, 0.0)
    bounded = _decentralised(spec, rounds=2, subproblem=Subproblem.BOUNDS).plan(mean, cov, 0.0)
    assert bounded.stats.cost == pytest.approx(embedded.stats.cost, rel=1e-6)
    np.testing.assert_allclose(bounded.controls, embedded.controls, atol=1e-3)


def test_jacobi_rounds_plan_finite_controls_inside_the_bounds():
    scenario, spec, _, _ = _small(3, steps=5)
    log = simulate(scenario, _decentralised(spec, rounds=2, order=RoundOrder.JACOBI), 0)
    assert np.all(np.isfinite(log.controls)) and np.all(np.abs(log.controls) <= 1.0)
    assert np.all(log.agent_solve_ms > 0)


def test_total_plan_loss_degrades_to_independent_agents():
    scenario = load_scenario("figure8").replace(steps=40)
    scenario = scenario.replace(planner=dataclasses.replace(scenario.planner, plan_loss=1.0))
    planner = make_planner("decentralised", scenario, TeamModel.from_scenario(scenario), np.random.default_rng(4))
    log = simulate(scenario, planner, 4)
    exchange = planner.inner.exchange
    assert exchange.sent == 40 * scenario.planner.rounds * 3 * 2 and exchange.lost == exchange.sent
    assert all(exchange.heard(i, j) is None for i in range(3) for j in range(3))
    # Each plans against teammates that hover, and the team still tracks the target.
    assert np.all(np.isfinite(log.controls))
    assert log.errors.mean() < 0.2


def test_registered_and_wrapped_by_the_recovery_search():
    scenario = load_scenario("figure8")
    planner = make_planner("decentralised", scenario, TeamModel.from_scenario(scenario), np.random.default_rng(0))
    assert isinstance(planner, RecoveringPlanner) and isinstance(planner.inner, DecentralisedPlanner)
    assert planner.name == "decentralised" and planner.reports_agent_times
    settings = planner.inner.settings
    assert (settings.rounds, settings.order, settings.exchange) == (2, RoundOrder.GAUSS_SEIDEL, ExchangeSettings())
    assert settings.max_iterations == 2  # planner.best_response_iterations
    exact = scenario.replace(planner=dataclasses.replace(scenario.planner, best_response_iterations=0))
    exact_planner = make_planner("decentralised", exact, TeamModel.from_scenario(exact), np.random.default_rng(0))
    assert exact_planner.inner.settings.max_iterations is None  # 0: the SQP's own limit


def _header_and_rows(path):
    with open(path, newline="") as handle:
        rows = list(csv.reader(handle))
    return rows[0], np.array(rows[1:], float)


def test_simulate_writes_per_agent_solve_times(tmp_path):
    out = tmp_path / "dec"
    argv = ["simulate", "figure8", "--method", "decentralised", "--steps", "4", "--quiet", "--out", str(out)]
    assert (
        main([*argv, "--rounds", "1", "--plan-loss", "0.3", "--plan-delay", "1", "--best-response-iterations", "3"])
        == 0
    )
    header, rows = _header_and_rows(out / "run_0.csv")
    iterations = rows[:, header.index("iterations")] if "iterations" in header else None
    if iterations is not None:  # one round of at most 3 SQP iterations per agent
        assert np.all(iterations <= 3)
    assert header[-4:] == ["solve_ms", "solve_ms_q0", "solve_ms_q1", "solve_ms_q2"]
    agents = rows[:, -3:]
    assert np.all(agents > 0)
    # The whole step contains each agent's share (set-up plus its own best responses).
    assert np.all(rows[:, -4] >= agents.max(axis=1))
    summary = (out / "summary.json").read_text()
    assert '"agent_step_ms_median"' in summary
    ours = tmp_path / "ours"
    assert main(["simulate", "figure8", "--steps", "2", "--quiet", "--out", str(ours)]) == 0
    header, _ = _header_and_rows(ours / "run_0.csv")
    assert header[-1] == "solve_ms" and not any(h.startswith("solve_ms_q") for h in header)


@pytest.mark.parametrize(
    ("options", "message"),
    [
        (["--rounds", "0"], "--rounds: must be in [1, 100], got 0"),
        (["--rounds", "two"], "--rounds: expected an integer, got 'two'"),
        (["--plan-loss", "1.5"], "--plan-loss: must be in [0.0, 1.0], got 1.5"),
        (["--plan-loss", "nan"], "--plan-loss: must be in [0.0, 1.0], got nan"),
        (["--plan-delay", "-1"], "--plan-delay: must be in [0, 1000], got -1"),
        (["--plan-delay", "0.5"], "--plan-delay: expected an integer, got '0.5'"),
        (["--method", "ours", "--rounds", "2"], "--rounds: only with --method decentralised (method is 'ours')"),
        (["--best-response-iterations", "-1"], "--best-response-iterations: must be in [0, 1000], got -1"),
        (
            ["--method", "ours", "--best-response-iterations", "3"],
            "--best-response-iterations: only with --method decentralised (method is 'ours')",
        ),
    ],
)
def test_bad_team_options_are_refused_in_one_line(tmp_path, capsys, options, message):
    out = tmp_path / "never"
    argv = ["simulate", "figure8", "--method", "decentralised", "--steps", "1", "--quiet", "--out", str(out)]
    assert main([*argv, *options]) == 2
    err = capsys.readouterr().err
    assert err == f"occtrack simulate: error: {message}\n"
    assert not out.exists()


def test_cell_summary_pairs_each_seed_with_ours():
    from occtrack.experiments.decentralised import cell_summary

    def run(mean, worst, agent=None):
        r = {"mean_error_m": mean, "max_error_m": worst, "step_ms_median": 10.0, "losses": 0}
        return r if agent is None else {**r, "agent_step_ms_median": agent}

    ours = [run(0.10, 0.2), run(0.10, 0.3), run(0.20, 0.4)]
    mine = [run(0.12, 0.2, 3.0), run(0.11, 0.3, 5.0), run(0.22, 0.5, 4.0)]
    cell = cell_summary(mine, ours)
    assert cell["mean_error_vs_ours"]["mean"] == pytest.approx((0.02 + 0.01 + 0.02) / 3)
    assert cell["mean_error_vs_ours"]["verdict"] == "higher"  # every seed higher, little spread
    assert cell["max_error_vs_ours"]["mean"] == pytest.approx(0.1 / 3)
    assert cell["mean_error_ratio"] == pytest.approx(0.45 / 0.40)
    assert cell["agent_step_ms_median"] == 4.0
    assert cell_summary(ours, ours)["agent_step_ms_median"] is None


def test_experiment_scenarios_carry_the_variant_and_the_team():
    from occtrack.experiments.decentralised import scenario_for, variants

    grid = variants()
    assert [v.label for v in grid] == [
        "ours",
        "K=1",
        "K=2",
        "K=4",
        "K=2, loss 10 %",
        "K=2, loss 30 %",
        "K=2, loss 50 %",
    ]
    scenario = scenario_for("spiral", 10, grid[-2])
    assert scenario.n_quads == 10 and scenario.trajectory.kind == "spiral"
    assert (scenario.planner.rounds, scenario.planner.plan_loss) == (2, 0.3)
    assert scenario_for("figure8", 3, grid[0]).quadrotors == load_scenario("figure8").quadrotors


def test_experiment_command_writes_every_cell(tmp_path):
    import json

    out = tmp_path / "exp"
    argv = ["experiment", "decentralised", "--runs", "1", "--steps", "3", "--teams", "2"]
    assert main([*argv, "--trajectories", "figure8", "--workers", "1", "--quiet", "--out", str(out)]) == 0
    payload = json.loads((out / "decentralised.json").read_text())
    cells = payload["cells"]
    assert len(cells) == 7
    ours = cells["figure8/n=2/ours"]
    assert ours["mean_error_ratio"] == 1.0 and ours["mean_error_vs_ours"]["mean"] == 0.0
    assert all(c["agent_step_ms_median"] > 0 for label, c in cells.items() if not label.endswith("ours"))
    assert "| figure8 | 2 | K=2, loss 30 % |" in (out / "decentralised.md").read_text()
    assert all((out / name).exists() for name in ("decentralised_errors.png", "decentralised_loss.png"))


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["experiment", "decentralised", "--teams", "0"], "--teams: expected positive integers, got '0'"),
        (["experiment", "decentralised", "--runs", "0"], "--runs, --workers and --steps: must be >= 1"),
        (["bench", "planner", "--decentralised", "--rounds", "0"], "--rounds: must be in [1, 100], got 0"),
        (
            ["bench", "planner", "--decentralised", "--best-response-iterations", "-2"],
            "--best-response-iterations: must be in [0, 1000], got -2",
        ),
    ],
)
def test_experiment_and_bench_options_are_checked(tmp_path, capsys, argv, message):
    assert main([*argv, "--out" if argv[0] == "experiment" else "--json", str(tmp_path / "x")]) == 2
    assert capsys.readouterr().err.strip().endswith(message)
    assert not (tmp_path / "x").exists()


def test_bench_reports_each_agents_step_against_the_centralised_one(tmp_path):
    import json

    path = tmp_path / "bench.json"
    argv = ["bench", "planner", "--quads", "2", "--steps", "3", "--reference", "none", "--decentralised"]
    assert main([*argv, "--rounds", "1", "--best-response-iterations", "1", "--json", str(path)]) == 0
    (row,) = json.loads(path.read_text())["results"]
    assert (row["decentralised_rounds"], row["decentralised_subproblem"]) == (1, "embed")
    assert row["decentralised_best_response_iterations"] == 1
    assert row["decentralised_agent_time_ratio"] == pytest.approx(
        row["decentralised_agent_ms_median"] / row["step_ms_median"]
    )
    assert row["decentralised_agent_cpu_ratio"] == pytest.approx(
        row["decentralised_agent_cpu_ms_median"] / row["step_cpu_ms_median"]
    )
    assert row["decentralised_agent_cpu_ms_median"] > 0
    # At every step the whole team (all agents in one process) takes at least its slowest agent.
    assert row["decentralised_team_step_ms_median"] >= row["decentralised_slowest_agent_ms_median"] > 0


def test_iteration_cap_carried_hessians_and_the_per_agent_deadline():
    _, spec, mean, cov = _small(2)
    capped = _decentralised(spec, rounds=3, max_iterations=2).plan(mean, cov, 0.0)
    assert 0 < capped.stats.iterations <= 3 * 2
    carried = _decentralised(spec, rounds=3, carry_hessian=True, record_rounds=True)
    for k in range(3):
        plan = carried.plan(mean, cov, k * spec.model.dt)
        assert np.all(np.diff(carried.round_costs) <= 1e-9 * np.abs(carried.round_costs[:-1]))
    assert all(B is not None and B.shape == (6, 6) for B in carried._hessians)
    late = DecentralisedPlanner(
        "decentralised",
        spec,
        1.0,
        5.0,
        1e-6,  # ms: spent by the set-up already, so no SQP iteration starts
        PlannerOptions(margin_time=0.25),
        DecentralisedOptions(rounds=2),
        np.random.default_rng(0),
    )
    plan = late.plan(mean, cov, 0.0)
    assert plan.stats.status == "deadline" and plan.stats.iterations == 0
    np.testing.assert_array_equal(plan.controls, 0.0)  # the warm start of a first plan

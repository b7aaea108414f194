"""Closed loop over the network: ``simulate --via-zenoh`` equals the in-process run (same seed)."""

import numpy as np
import pytest

from occtrack.cli import main
from occtrack.models import TeamModel
from occtrack.scenario import load_scenario
from occtrack.sim.run import planner_rng, simulate
from server.remote_planner import RemotePlanner
from server.testing import loopback_endpoint, running_service, wait_for
from solvers import PLANNERS, make_planner

STEPS = 6


@pytest.mark.parametrize("method", ["chain", "ours"])
def test_remote_planner_reproduces_in_process_run(method):
    if method not in PLANNERS:
        pytest.skip(f"{method} not registered")
    scenario = load_scenario("figure8")
    model = TeamModel.from_scenario(scenario)
    local = simulate(scenario, make_planner(method, scenario, model, planner_rng(3)), 3, STEPS)
    with (
        running_service() as (svc, endpoint),
        RemotePlanner(endpoint, method, scenario, seed=3, timeout=30.0) as planner,
    ):
        remote = simulate(scenario, planner, 3, STEPS)
        again = simulate(scenario, planner, 3, STEPS)  # reset() gives a fresh planner: same run
        assert planner.calls == 2 * STEPS
    # JSON carries doubles exactly and the service plans with the same planner, scenario and
    # random stream, so the runs are identical; 1e-9 leaves room for BLAS threading noise.
    for run in (remote, again):
        np.testing.assert_allclose(run.controls, local.controls, rtol=0, atol=1e-9)
        np.testing.assert_allclose(run.target_est, local.target_est, rtol=0, atol=1e-9)
        np.testing.assert_allclose(run.quads_true, local.quads_true, rtol=0, atol=1e-9)
    assert remote.statuses == local.statuses


def test_simulate_cli_via_zenoh_matches_in_process(tmp_path, capsys):
    with running_service() as (svc, endpoint):
        code = main(
            [
                "simulate",
                "figure8",
                "--method",
                "chain",
                "--steps",
                "4",
                "--seed",
                "2",
                "--quiet",
                "--via-zenoh",
                endpoint,
                "--out",
                str(tmp_path / "remote"),
            ]
        )
        assert code == 0
        assert wait_for(lambda: svc.stats.replies == 4, 2.0), svc.stats  # counted just after the reply
    assert (
        main(
            [
                "simulate",
                "figure8",
                "--method",
                "chain",
                "--steps",
                "4",
                "--seed",
                "2",
                "--quiet",
                "--out",
                str(tmp_path / "local"),
            ]
        )
        == 0
    )

    def columns(folder):
        lines = (folder / "run_2.csv").read_text().splitlines()
        header = lines[0].split(",")
        keep = [i for i, name in enumerate(header) if "ms" not in name]  # wall times differ
        return [[row.split(",")[i] for i in keep] for row in lines]

    assert columns(tmp_path / "remote") == columns(tmp_path / "local")


def test_simulate_cli_via_zenoh_without_service_fails_cleanly(tmp_path, capsys, monkeypatch):
    import server.remote_planner

    monkeypatch.setattr(server.remote_planner, "DEFAULT_CONNECT_TIMEOUT_S", 0.5)
    code = main(
        [
            "simulate",
            "figure8",
            "--method",
            "chain",
            "--steps",
            "2",
            "--quiet",
            "--via-zenoh",
            loopback_endpoint(),
            "--out",
            str(tmp_path),
        ]
    )
    assert code == 2
    assert "--via-zenoh" in capsys.readouterr().err

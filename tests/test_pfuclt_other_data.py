"""PF-UCLT on "other people's data": datasets written by tests/team_writer.py, which knows only the
documented format (docs/pfuclt.md) and has its own physics (unicycle robots, a ball simulated at
200 Hz that bounces off walls and the ground and is kicked into the air, observations at
12 Hz at time stamps offset from the 30 Hz odometry). meta.json states the true values.

Measured on the seeds used here (31, 32; 30 s, 4 robots): PF-UCLT robots 2.1 / 2.0 cm and
object 10.3 / 9.4 cm on clean data; with 20 % gross outliers 1.9 / 1.6 cm and 12.4 / 7.6 cm,
against the joint EKF's 21.5 / 21.9 cm and 61 / 51 cm (on clean data the EKF: 1.2 / 1.0 cm and
7.6 / 6.9 cm). Seeds 21-23 gave the same picture (robots 1.3-1.6 cm clean, 1.4-1.7 cm with
outliers).
"""

import numpy as np
import pytest

from occtrack.pfuclt.dataset import read_dataset
from occtrack.pfuclt.metrics import object_errors, robot_errors
from occtrack.pfuclt.runner import run_method
from tests.team_writer import TeamSpec, write_team_dataset


def _medians(ds, method):
    res = run_method(ds, method, 0)
    robots = np.median(np.concatenate(list(robot_errors(ds, res.t, res.robots).values())))
    return float(robots), float(np.median(object_errors(ds, res.t, res.object_position)))


@pytest.mark.parametrize("seed", [31, 32])
def test_pfuclt_on_an_independent_writers_data(seed, tmp_path):
    clean = read_dataset(write_team_dataset(TeamSpec(seed=seed, duration=30.0), tmp_path / "clean"))
    dirty = read_dataset(write_team_dataset(TeamSpec(seed=seed, duration=30.0, outliers=0.2), tmp_path / "dirty"))
    robots, obj = _medians(clean, "pfuclt")
    assert robots < 0.03 and obj < 0.15, (robots, obj)
    robots_o, obj_o = _medians(dirty, "pfuclt")
    ekf_robots_o, ekf_obj_o = _medians(dirty, "ekf")
    assert robots_o < 2.0 * robots and robots_o < ekf_robots_o, (robots, robots_o, ekf_robots_o)
    assert obj_o < ekf_obj_o, (obj_o, ekf_obj_o)

"""The planner's figures of ``simulate --plot``: files, the data behind the visibility timeline,
percentile bands, the top view's markers and footprints."""

import json

import numpy as np
import pytest

from occtrack.cli import main
from occtrack.models import TeamModel
from occtrack.plots import _band, _pyplot, top_view_figure
from occtrack.plots_timeline import visibility_timeline
from occtrack.scenario import scenario_from_mapping
from occtrack.sim.run import planner_rng, simulate
from occtrack.visibility import in_frustum, true_visibility
from solvers import make_planner


def _run(scenario, steps, seed=0, method="ours"):
    model = TeamModel.from_scenario(scenario)
    return simulate(scenario, make_planner(method, scenario, model, planner_rng(seed)), seed, steps=steps)


def test_simulate_plot_writes_every_figure(tmp_path):
    out = tmp_path / "out"
    assert main(["simulate", "wall", "--steps", "12", "--runs", "2", "--plot", "--quiet", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    names = sorted(p.split("/")[-1] for p in summary["figures"])
    assert names == ["altitude_0.png", "error_and_covariance.png", "top_view_0.png", "visibility_0.png"]
    for name in names:
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and (out / name).stat().st_size > 10_000


def test_the_visibility_timeline_is_the_simulation_log():
    """Recomputed from the logged true states: what each camera saw, and what was in its frustum
    but hidden; the wall hides the tip of the target's right lobe from a global camera that sees
    the ground."""
    scenario = scenario_from_mapping(
        {
            "global_camera": {"half_angle_x": 0.6, "half_angle_y": 0.6, "far": 5.0, "noise_growth": 0.05},
            "occluders": [{"polygon": [[0.8, -0.35], [1.2, -0.35], [1.2, 0.35], [0.8, 0.35]], "height": 2.0}],
            "quadrotors": {"initial_positions": [[0.4, 0.0, 2.6], [-0.2, 0.35, 2.0], [-0.2, -0.35, 1.4]]},
        }
    )
    log = _run(scenario, 40)
    model = TeamModel.from_scenario(scenario)
    timelines = {t.camera: t for t in visibility_timeline(log)}
    assert list(timelines) == ["global", "q0", "q1", "q2"]
    assert timelines["q1"].bodies == ("target", "q0", "q2")
    labels = [m.label for m in model.measurements]
    for k in range(log.steps):
        x = np.zeros(model.layout.dim)
        x[model.layout.quads] = log.quads_true[k + 1].ravel()
        x[model.layout.target] = log.target_true[k + 1]
        seen, framed = true_visibility(model, x), in_frustum(model, x)
        for camera, timeline in timelines.items():
            for row, body in enumerate(timeline.bodies):
                index = labels.index(f"{camera}->{body}")
                assert timeline.seen[row, k] == seen[index]
                assert timeline.occluded[row, k] == (framed[index] and not seen[index])
    hidden = timelines["global"].occluded[0]
    assert hidden.sum() >= 5  # the target behind the wall, seen from the global camera
    assert not (hidden & timelines["global"].seen[0]).any()


def test_bands_are_percentiles_and_never_below_zero():
    rng = np.random.default_rng(3)
    series = np.abs(rng.normal(0.0, 1.0, (10, 50))) * np.array([0.01] * 9 + [5.0])[:, None]  # one wild run
    plt = _pyplot()
    fig, ax = plt.subplots()
    _band(ax, np.arange(50), series, "error", "C0")
    band = ax.collections[0].get_paths()[0].vertices[:, 1]
    assert band.min() >= 0.0  # a mean minus 1.96 standard errors would be far below zero here
    np.testing.assert_allclose(ax.lines[0].get_ydata(), np.median(series, axis=0))
    assert band.max() == pytest.approx(np.percentile(series, 95, axis=0).max())
    plt.close(fig)


@pytest.mark.parametrize("count", [3, 5])
def test_top_view_marks_starts_estimates_and_draws_the_global_camera_once(count):
    from matplotlib.patches import Polygon, Rectangle

    wall = {"polygon": [[0.8, -0.35], [1.2, -0.35], [1.2, 0.35], [0.8, 0.35]], "height": 2.0, "name": "wall"}
    scenario = scenario_from_mapping({"quadrotors": {"count": count}, "occluders": [wall]})
    log = _run(scenario, 8, method="hover")
    fig = top_view_figure(log, scenario, instants=4)
    ax = fig.axes[0]
    rectangles = [p for p in ax.patches if isinstance(p, Rectangle)]
    dashed = [p for p in rectangles if p.get_linestyle() == "--"]
    assert len(dashed) == 1  # the global camera, once
    instants = 2 if count >= 4 else 4  # crowded teams: fewer footprints, lightly filled
    assert len(rectangles) - 1 == instants * count
    assert all(p.get_fill() for p in rectangles if p not in dashed) == (count >= 4)
    starts = [line for line in ax.lines if line.get_marker() == "^"]
    assert len(starts) == count
    dashed_paths = [line for line in ax.lines if line.get_linestyle() == "--" and len(line.get_xdata()) == 9]
    assert len(dashed_paths) == count + 1  # every quadrotor's estimate and the target's
    assert sum(isinstance(p, Polygon) for p in ax.patches) == 1  # the wall
    _pyplot().close(fig)


def test_large_teams_get_one_compact_timeline_of_the_target(tmp_path):
    from occtrack.plots_timeline import plot_visibility_timeline

    scenario = scenario_from_mapping({"quadrotors": {"count": 12, "layout": "grid"}})
    log = _run(scenario, 3, method="hover")
    path = plot_visibility_timeline(log, tmp_path / "v.png")
    from PIL import Image

    width, height = Image.open(path).size
    assert height < 1000  # 13 rows in one panel, not 13 panels of 12 rows

"""``experiment pfuclt-robustness``: PF-UCLT and the baselines on data that is not what they assume.

Four sweeps, each over generated datasets (N robots, 40 s, range 3.5 m, occlusions; dataset
``d`` of every sweep has seed ``seed + d``, so the sweeps share their worlds):

- ``acceleration``: meta.json states the object's horizontal acceleration std (the generator's
  true one is ``true_accel``, 2 m/s^2); the filters are given each of ``accel_values`` instead
  (``--accel-std``), for every method. The value equal to the true one is what a user who
  states the truth gets; the others show what tuning could gain.
- ``outliers``: a fraction of the landmark and object observations replaced by gross outliers
  (``generate-dataset --outlier-fraction``).
- ``odometry``: the filters are given the true odometry alphas times each of ``alpha_factors``
  (``--odometry-alphas``; the alphas scale variances, so 4 is twice the std).
- ``biased``: without and with a teammate worse than stated (``--biased-robot 2``: offset 0.1 m,
  extra noise 0.3 m, odometry noise std x 2, none of it stated). Its robot error is also
  reported apart (``robot_error_biased_median_m``): an offset shared by its landmark and object
  observations cannot be seen, so its pose is off by about the offset for every method.

Errors are those of summary.json (Section IV-C), pooled over the datasets and the robots:
``robot_error_median_m`` and ``target_error_median_m`` per method. ``independent`` is the
fusion with the lowest pooled object error in that condition (named in ``fusion``).
"""

from __future__ import annotations

import dataclasses
from dataclasses import asdict, dataclass

import numpy as np

from occtrack.pfuclt.baselines.independent import fuse
from occtrack.pfuclt.choices import Fusion
from occtrack.pfuclt.generator import GeneratorSettings, generate
from occtrack.pfuclt.metrics import object_errors, robot_errors
from occtrack.pfuclt.runner import run_method

SWEEPS = ("acceleration", "outliers", "odometry", "biased")
METHODS = ("pfuclt", "naive", "independent", "ekf")
BIASED_ROBOT = 2


@dataclass(frozen=True)
class RobustnessSettings:
    """The experiment's settings (SI units); the field names are the report's ``settings`` keys."""

    robots: tuple[int, ...] = (4,)
    datasets: int = 3
    duration: float = 40.0
    particles: int = 250
    seed: int = 0
    methods: tuple[str, ...] = METHODS
    sweeps: tuple[str, ...] = SWEEPS
    true_accel: float = 2.0
    """The generator's true horizontal acceleration std, m/s^2, stated in meta.json."""
    accel_values: tuple[float, ...] = (0.25, 0.5, 1.0, 2.0, 4.0, 30.0)
    """Acceleration std given to the filters, m/s^2."""
    outlier_fractions: tuple[float, ...] = (0.0, 0.05, 0.2)
    alpha_factors: tuple[float, ...] = (0.5, 1.0, 2.0, 4.0)


def _conditions(s: RobustnessSettings, sweep: str):
    """(value, generator changes, filter options, ekf options) of each point of a sweep."""
    if sweep == "acceleration":
        return [(a, {}, {"accel_std": a}, {"accel_std": a}) for a in s.accel_values]
    if sweep == "outliers":
        return [(f, {"outlier_fraction": f}, {}, {}) for f in s.outlier_fractions]
    if sweep == "odometry":
        base = np.asarray(GeneratorSettings().odometry_alphas)
        out = []
        for k in s.alpha_factors:
            alphas = tuple(float(a) for a in k * base)
            out.append((k, {}, {"odometry_alphas": alphas}, {"odometry_alphas": alphas}))
        return out
    if sweep == "biased":
        return [(0, {}, {}, {}), (BIASED_ROBOT, {"biased_robot": BIASED_ROBOT}, {}, {})]
    raise ValueError(f"unknown sweep {sweep!r}; choose from {SWEEPS}")


def run_count(s: RobustnessSettings) -> int:
    return sum(len(_conditions(s, w)) for w in s.sweeps) * len(s.robots) * s.datasets * len(s.methods)


def _pooled(values: list[np.ndarray]) -> float | None:
    v = np.concatenate(values) if values else np.zeros(0)
    return float(np.median(v)) if len(v) else None


def _one(ds, method, seed, s, filter_options, ekf_options):
    """Per-step robot errors by robot id, object errors (per fusion for independent)."""
    res = run_method(ds, method, seed, particles=s.particles, filter_options=filter_options, ekf_options=ekf_options)
    robots = robot_errors(ds, res.t, res.robots)
    if method != "independent":
        return robots, {method: object_errors(ds, res.t, res.object_position)}
    info = res.info
    return robots, {
        f: object_errors(ds, res.t, fuse(info["objects"], info["log_w"], info["inv_trace"], f)) for f in Fusion
    }


def run_robustness(s: RobustnessSettings, progress=lambda: None):
    """Every sweep's report and the per-step errors the figures are drawn from."""
    report = {"experiment": "pfuclt-robustness", "settings": asdict(s), "sweeps": {}}
    for sweep in s.sweeps:
        rows = []
        for value, changes, filter_options, ekf_options in _conditions(s, sweep):
            for n in s.robots:
                row = {"value": value, "robots": n, "methods": {}}
                pooled = {m: {"robot": [], "biased": [], "object": {}} for m in s.methods}
                for d in range(s.datasets):
                    gs = dataclasses.replace(GeneratorSettings(robots=n, duration=s.duration), **changes)
                    gs = dataclasses.replace(gs, target_accel_std=s.true_accel)
                    ds = generate(gs, np.random.default_rng(s.seed + 100 * n + d))
                    for method in s.methods:
                        robots, objects = _one(ds, method, s.seed + d, s, filter_options, ekf_options)
                        for rid, e in robots.items():
                            pooled[method]["biased" if rid == changes.get("biased_robot") else "robot"].append(e)
                        for name, e in objects.items():
                            pooled[method]["object"].setdefault(name, []).append(e)
                        progress()
                for method, p in pooled.items():
                    objects = {name: _pooled(v) for name, v in p["object"].items()}
                    best = min(objects, key=lambda k: np.inf if objects[k] is None else objects[k])
                    entry = {"robot_error_median_m": _pooled(p["robot"]), "target_error_median_m": objects[best]}
                    if method == "independent":
                        entry["fusion"] = best
                        entry["target_error_by_fusion"] = objects
                    if p["biased"]:
                        entry["robot_error_biased_median_m"] = _pooled(p["biased"])
                    row["methods"][method] = entry
                rows.append(row)
        report["sweeps"][sweep] = {"parameter": _PARAMETERS[sweep], "axis": AXES[sweep], "results": rows}
    return report


#: Short axis labels of the figures.
AXES = {
    "acceleration": "acceleration std given, m/s^2 (true 2)",
    "outliers": "gross outlier fraction",
    "odometry": "factor on the true alphas given",
    "biased": "biased teammate (0: none)",
}
_PARAMETERS = {
    "acceleration": "acceleration std given to the filters, m/s^2 (true: settings.true_accel)",
    "outliers": "fraction of observations that are gross outliers",
    "odometry": "factor on the true odometry alphas given to the filters",
    "biased": "robot id of the biased teammate (0: none)",
}


def markdown_tables(report: dict) -> str:
    """One Markdown table per sweep: robot / object median errors in cm, per method."""
    lines = []
    for sweep, data in report["sweeps"].items():
        rows = data["results"]
        methods = list(rows[0]["methods"]) if rows else []
        lines.append(f"**{sweep}** ({data['parameter']})\n")
        lines.append("| N | value | " + " | ".join(f"{m} robots / object (cm)" for m in methods) + " |")
        lines.append("| --- | --- | " + " | ".join("---" for _ in methods) + " |")
        for row in sorted(rows, key=lambda r: r["robots"]):  # stable: each N's values in sweep order
            cells = []
            for m in methods:
                e = row["methods"][m]
                r, o = e["robot_error_median_m"], e["target_error_median_m"]
                cell = " / ".join("-" if v is None else f"{100 * v:.1f}" for v in (r, o))
                if "robot_error_biased_median_m" in e:
                    cell += f" (biased robot {100 * e['robot_error_biased_median_m']:.1f})"
                if "fusion" in e:
                    cell += f" [{e['fusion']}]"
                cells.append(cell)
            lines.append(f"| {row['robots']} | {row['value']:g} | " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)

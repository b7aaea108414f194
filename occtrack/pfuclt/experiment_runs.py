"""The paper's simulation experiments (Section V and, in simulation, VI-B): runs and statistics.

Each ``run_*`` function generates its datasets with seeded generators, runs the estimators
through :func:`occtrack.pfuclt.runner.run_method`, and returns ``(report, samples)``: a
JSON-ready report and the raw per-step errors or times the figures are drawn from
(:mod:`occtrack.pfuclt.experiment_plots`). ``progress`` is a callable advanced once per run.

- :func:`run_fig2` (Section V-A, Fig. 2): 4 robots, landmark range 2 m, object range unlimited,
  no occlusions, one 8-min dataset, 10 runs of PF-UCLT and of independent PFs, M = 300; the
  independent PFs' object estimates fused by every method of Section V-A.
- :func:`run_fig3` (Section V-B1, Fig. 3): time per iteration against N = 2..10, unbounded
  range, without (subexperiment A) and with (B) occlusions, 3 datasets x 2 runs per N, M = 250.
- :func:`run_fig4` (Section V-B2, Fig. 4): accuracy against N = 2..10, range 3 m, occlusions,
  10 datasets x 2 runs, M = 250, PF-UCLT and the naive joint PF at the same M.
- :func:`run_failures` (Section VI-B, Figs. 6-9, here in simulation): permanent and temporary
  communication and vision failures of 1, 2 and 3 teammates of robot 1, at the paper's times.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from occtrack.pfuclt.bench import linear_fit
from occtrack.pfuclt.choices import DropKind, FailureScenario, Fusion, RobotRecovery, parse_choice, values
from occtrack.pfuclt.drops import Drop, apply_drops
from occtrack.pfuclt.generator import GeneratorSettings, generate
from occtrack.pfuclt.metrics import object_errors, robot_errors
from occtrack.pfuclt.runner import run_method

INF = float("inf")


def _median(x) -> float | None:
    x = np.asarray(x)
    return float(np.median(x)) if x.size else None


def _mean(x) -> float | None:
    x = np.asarray(x)
    return float(np.mean(x)) if x.size else None


def _cat(arrays) -> np.ndarray:
    arrays = [np.asarray(a, dtype=float).ravel() for a in arrays]
    return np.concatenate(arrays) if arrays else np.zeros(0)


def _ms(result) -> tuple[float, float]:
    ms = result.seconds[result.updated] * 1e3 if result.updated.any() else result.seconds * 1e3
    return float(np.median(ms)), float(np.mean(ms))


def _noop(*_args, **_kw) -> None:
    return None


# ----------------------------------------------------------------------------- Fig. 2


@dataclass(frozen=True)
class Fig2Settings:
    """Section V-A: proof of concept (SI units). The field names are the report's ``settings`` keys."""

    robots: int = 4
    duration: float = 480.0
    """Dataset length, s (the paper: an 8-min dataset)."""
    runs: int = 10
    """Runs of each estimator on the same dataset (different filter seeds)."""
    particles: int = 300
    """M for PF-UCLT and for each independent PF (the paper: 300)."""
    landmark_range: float = 2.0
    target_range: float = INF
    occlusions: bool = False
    seed: int = 0
    """Dataset seed; run r uses filter seed ``seed + r``."""


def run_fig2(s: Fig2Settings, progress=_noop):
    from occtrack.pfuclt.baselines.independent import fuse

    ds = generate(
        GeneratorSettings(
            robots=s.robots,
            duration=s.duration,
            landmark_range=s.landmark_range,
            target_range=s.target_range,
            occlusions=s.occlusions,
        ),
        np.random.default_rng(s.seed),
    )
    ids = [str(r) for r in ds.meta.robots]
    rob = {m: {r: [] for r in ids} for m in ("independent", "pfuclt")}
    object_err = {m: [] for m in (*Fusion, "pfuclt")}
    runs = []
    for run in range(s.runs):
        seed = s.seed + run
        entry = {"run": run, "seed": seed, "robot_error_median_m": {}, "target_error_median_m": {}}
        for method in ("independent", "pfuclt"):
            res = run_method(ds, method, seed, particles=s.particles)
            errs = robot_errors(ds, res.t, res.robots)
            entry["robot_error_median_m"][method] = {str(r): _median(e) for r, e in errs.items()}
            for r, e in errs.items():
                rob[method][str(r)].append(e)
            fusions = tuple(Fusion) if method == "independent" else ("pfuclt",)
            for f in fusions:
                est = (
                    res.object_position
                    if f == "pfuclt"
                    else fuse(res.info["objects"], res.info["log_w"], res.info["inv_trace"], f)
                )
                e = object_errors(ds, res.t, est)
                object_err[f].append(e)
                entry["target_error_median_m"][f] = _median(e)
            progress()
        runs.append(entry)
    rob = {m: {r: _cat(v) for r, v in d.items()} for m, d in rob.items()}
    object_err = {f: _cat(v) for f, v in object_err.items()}
    report = {
        "experiment": "pfuclt-fig2",
        "settings": asdict(s),
        "robots": ids,
        "robot_error_median_m": {m: {r: _median(e) for r, e in d.items()} for m, d in rob.items()},
        "robot_error_mean_m": {m: {r: _mean(e) for r, e in d.items()} for m, d in rob.items()},
        "target_error_median_m": {f: _median(e) for f, e in object_err.items()},
        "target_error_mean_m": {f: _mean(e) for f, e in object_err.items()},
        "pfuclt_beats_every_fusion": bool(all(_median(object_err["pfuclt"]) < _median(object_err[f]) for f in Fusion)),
        "runs": runs,
    }
    return report, {"robot": rob, "object": object_err}


# ----------------------------------------------------------------------------- Fig. 3


@dataclass(frozen=True)
class Fig3Settings:
    """Section V-B1: computation time against N (SI units)."""

    robots: tuple[int, ...] = (2, 3, 4, 5, 6, 7, 8, 9, 10)
    datasets: int = 3
    runs: int = 2
    duration: float = 60.0
    """Dataset length, s (the paper does not give it)."""
    particles: int = 250
    methods: tuple[str, ...] = ("pfuclt", "naive")
    seed: int = 0


FIG3_SUBEXPERIMENTS = {"A": False, "B": True}
"""Subexperiment name -> occlusions on (both with unbounded range)."""


def run_fig3(s: Fig3Settings, progress=_noop):
    rows = []
    for sub, occl in FIG3_SUBEXPERIMENTS.items():
        for n in s.robots:
            for d in range(s.datasets):
                dseed = s.seed + 1000 * n + d
                ds = generate(
                    GeneratorSettings(
                        robots=n, duration=s.duration, landmark_range=INF, target_range=INF, occlusions=occl
                    ),
                    np.random.default_rng(dseed),
                )
                for run in range(s.runs):
                    for method in s.methods:
                        res = run_method(ds, method, s.seed + run, particles=s.particles)
                        med, mean = _ms(res)
                        rows.append(
                            {
                                "subexperiment": sub,
                                "occlusions": occl,
                                "method": method,
                                "robots": n,
                                "dataset_seed": dseed,
                                "run": run,
                                "iteration_ms_median": med,
                                "iteration_ms_mean": mean,
                            }
                        )
                        progress()
    fits = {}
    for sub in FIG3_SUBEXPERIMENTS:
        for method in s.methods:
            sel = [r for r in rows if r["subexperiment"] == sub and r["method"] == method]
            fits[f"{sub}/{method}"] = linear_fit([r["robots"] for r in sel], [r["iteration_ms_mean"] for r in sel])
    report = {
        "experiment": "pfuclt-fig3",
        "settings": {**asdict(s), "robots": list(s.robots), "methods": list(s.methods)},
        "results": rows,
        "fits": fits,
    }
    return report, {"rows": rows, "fits": fits}


# ----------------------------------------------------------------------------- Fig. 4


@dataclass(frozen=True)
class Fig4Settings:
    """Section V-B2: accuracy against N (SI units)."""

    robots: tuple[int, ...] = (2, 3, 4, 5, 6, 7, 8, 9, 10)
    datasets: int = 10
    runs: int = 2
    duration: float = 60.0
    """Dataset length, s (the paper does not give it)."""
    particles: int = 250
    obs_range: float = 3.0
    occlusions: bool = True
    methods: tuple[str, ...] = ("pfuclt", "naive")
    seed: int = 0


def run_fig4(s: Fig4Settings, progress=_noop):
    rob = {m: {n: [] for n in s.robots} for m in s.methods}
    object_err = {m: {n: [] for n in s.robots} for m in s.methods}
    ms = {m: {n: [] for n in s.robots} for m in s.methods}
    vis = {n: [] for n in s.robots}
    for n in s.robots:
        for d in range(s.datasets):
            ds = generate(
                GeneratorSettings(
                    robots=n,
                    duration=s.duration,
                    landmark_range=s.obs_range,
                    target_range=s.obs_range,
                    occlusions=s.occlusions,
                ),
                np.random.default_rng(s.seed + 1000 * n + d),
            )
            obs_t = np.unique(np.concatenate([ds.landmark_obs["t"], ds.object_obs["t"]]))
            vis[n].append(len(np.unique(ds.object_obs["t"])) / max(len(obs_t), 1))
            for run in range(s.runs):
                for method in s.methods:
                    res = run_method(ds, method, s.seed + run, particles=s.particles)
                    rob[method][n].append(_cat(robot_errors(ds, res.t, res.robots).values()))
                    object_err[method][n].append(object_errors(ds, res.t, res.object_position))
                    ms[method][n].append(res.seconds[res.updated] * 1e3)
                    progress()
    rob = {m: {n: _cat(v) for n, v in d.items()} for m, d in rob.items()}
    object_err = {m: {n: _cat(v) for n, v in d.items()} for m, d in object_err.items()}
    ms = {m: {n: _cat(v) for n, v in d.items()} for m, d in ms.items()}
    per_n = []
    for n in s.robots:
        entry = {"robots": n, "target_visible_fraction": _mean(vis[n])}
        for m in s.methods:
            entry[m] = {
                "robot_error_median_m": _median(rob[m][n]),
                "robot_error_p75_m": _q(rob[m][n], 75),
                "target_error_median_m": _median(object_err[m][n]),
                "target_error_p75_m": _q(object_err[m][n], 75),
                "iteration_ms_median": _median(ms[m][n]),
            }
        per_n.append(entry)
    report = {
        "experiment": "pfuclt-fig4",
        "settings": {**asdict(s), "robots": list(s.robots), "methods": list(s.methods)},
        "results": per_n,
    }
    return report, {"robot": rob, "object": object_err, "ms": ms, "visible": {n: _mean(v) for n, v in vis.items()}}


def _q(x, p) -> float | None:
    x = np.asarray(x)
    return float(np.percentile(x, p)) if x.size else None


# ----------------------------------------------------------------------------- Figs. 6-9


@dataclass(frozen=True)
class FailureSettings:
    """Section VI-B in simulation: robot 1 runs the filter; teammates 2, 3, 4 fail (SI units)."""

    duration: float = 360.0
    """Dataset length, s (the paper's dataset portion: about 360 s)."""
    runs: int = 1
    """Filter seeds per situation for the PF methods (MMG-O is deterministic: one run)."""
    particles: int = 250
    methods: tuple[str, ...] = ("pfuclt", "mmgo")
    seed: int = 0
    mmgo_stride: int = 1
    robot_recovery: RobotRecovery = RobotRecovery.LANDMARKS
    """PF methods: ``landmarks`` (re-localise lost robots, our default) or ``none`` (Algorithm 1 only)."""
    settle: float = 10.0
    """Temporary failures: ``robot_error_after_median_m`` counts from this many s after a failure ends."""

    def __post_init__(self):
        object.__setattr__(self, "robot_recovery", parse_choice(RobotRecovery, self.robot_recovery, "robot recovery"))


FAILURE_SCENARIOS = values(FailureScenario)
FAILURE_FIGURES = dict(zip(FailureScenario, ("fig6", "fig7", "fig8", "fig9"), strict=True))
# The paper's failure intervals on its ~360 s dataset, per number of failed robots (VI-B1, VI-B2).
_PERMANENT = {1: [(2, 80, INF)], 2: [(2, 80, INF), (3, 85, INF)], 3: [(2, 80, INF), (3, 85, INF), (4, 92, INF)]}
_TEMPORARY = {1: [(2, 80, 120)], 2: [(2, 80, 112), (3, 85, 120)], 3: [(2, 80, 112), (3, 85, 120), (4, 92, 128)]}


def failure_drops(scenario: FailureScenario | str, failed: int, duration: float) -> list[Drop]:
    """The paper's drops for ``failed`` robots, times scaled by ``duration / 360`` if shorter."""
    scenario = parse_choice(FailureScenario, scenario, "failure scenario")
    if failed == 0:
        return []
    permanent = scenario in (FailureScenario.PERMANENT_COMM, FailureScenario.PERMANENT_VISION)
    table = _PERMANENT if permanent else _TEMPORARY
    comm = scenario in (FailureScenario.PERMANENT_COMM, FailureScenario.TEMPORARY_COMM)
    kind = DropKind.COMM if comm else DropKind.VISION
    scale = min(1.0, duration / 360.0)
    return [Drop(kind, r, t0 * scale, t1 * scale if np.isfinite(t1) else INF) for r, t0, t1 in table[failed]]


def run_failures(s: FailureSettings, progress=_noop):
    ds = generate(GeneratorSettings(robots=4, duration=s.duration), np.random.default_rng(s.seed))
    ids = [str(r) for r in ds.meta.robots]
    samples = {}
    report = {
        "experiment": "pfuclt-failures",
        "settings": {**asdict(s), "methods": list(s.methods)},
        "robots": ids,
        "running_robot": 1,
        "scenarios": {},
    }
    for scenario in FailureScenario:
        rep = report["scenarios"][scenario] = {"figure": FAILURE_FIGURES[scenario], "situations": {}}
        samples[scenario] = {}
        for failed in range(4):
            first = FailureScenario.PERMANENT_COMM
            if failed == 0 and scenario != first:
                # The no-failure reference is the same for every scenario: computed once.
                samples[scenario][0] = samples[first][0]
                rep["situations"]["0"] = report["scenarios"][first]["situations"]["0"]
                continue
            drops = failure_drops(scenario, failed, s.duration)
            received = apply_drops(ds, drops)
            sit = rep["situations"][str(failed)] = {
                "drops": [
                    {"kind": d.kind, "robot": d.robot_id, "t0": d.t0, "t1": None if np.isinf(d.t1) else d.t1}
                    for d in drops
                ]
            }
            samples[scenario][failed] = {}
            for method in s.methods:
                rob = {r: [] for r in ids}
                after = {str(d.robot_id): [] for d in drops if np.isfinite(d.t1)}
                object_err = []
                for run in range(1 if method == "mmgo" else s.runs):
                    res = run_method(
                        received,
                        method,
                        s.seed + run,
                        particles=s.particles,
                        filter_options={"robot_recovery": s.robot_recovery},
                        mmgo_options={"stride": s.mmgo_stride},
                    )
                    for r, e in robot_errors(ds, res.t, res.robots, drops).items():
                        rob[str(r)].append(e)
                    for d in drops:
                        if np.isfinite(d.t1):
                            late = res.t >= d.t1 + s.settle
                            after[str(d.robot_id)].append(robot_errors(ds, res.t[late], res.robots[late])[d.robot_id])
                    object_err.append(object_errors(ds, res.t, res.object_position))
                    progress()
                rob = {r: _cat(v) for r, v in rob.items()}
                object_err = _cat(object_err)
                samples[scenario][failed][method] = {"robot": rob, "object": object_err}
                sit[method] = {
                    "robot_error_median_m": {r: _median(e) for r, e in rob.items()},
                    "robot_error_mean_m": {r: _mean(e) for r, e in rob.items()},
                    "target_error_median_m": _median(object_err),
                    "target_error_mean_m": _mean(object_err),
                }
                if after:
                    # Temporary failures: has each failed teammate re-localised (paper VI-B2, Fig. 9)?
                    sit[method]["robot_error_after_median_m"] = {r: _median(_cat(v)) for r, v in after.items()}
    return report, samples


def failure_run_count(s: FailureSettings) -> int:
    per = sum(1 if m == "mmgo" else s.runs for m in s.methods)
    return per * (1 + 3 * len(FAILURE_SCENARIOS))

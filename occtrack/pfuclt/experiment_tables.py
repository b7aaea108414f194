"""Markdown tables of the PF-UCLT experiments (``DIR/<name>.md``, also printed), from the reports
of :mod:`occtrack.pfuclt.experiment_runs`: errors in cm, times in ms, ``-`` where nothing was measured."""

from __future__ import annotations

from occtrack.pfuclt.bench import format_linear_fit
from occtrack.pfuclt.experiment_robustness import markdown_tables as robustness_tables


def _cm(value) -> str:
    return "-" if value is None else f"{100 * value:.1f}"


def _ms(value) -> str:
    return "-" if value is None else f"{value:.2f}"


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    return [
        "| " + " | ".join(header) + " |",
        "| " + " | ".join("---" for _ in header) + " |",
        *("| " + " | ".join(r) + " |" for r in rows),
        "",
    ]


def fig2_tables(report: dict) -> str:
    """Fig. 2: median robot errors per robot and median object error per fusion (cm)."""
    s = report["settings"]
    lines = [
        f"**pfuclt-fig2**: {s['robots']} robots, {s['duration']:g} s, {s['runs']} runs, M = {s['particles']}\n",
        "Robot error, median (cm)\n",
    ]
    robots = report["robots"]
    rows = [[m] + [_cm(report["robot_error_median_m"][m][r]) for r in robots] for m in report["robot_error_median_m"]]
    lines += _table(["method", *(f"robot {r}" for r in robots)], rows)
    lines.append("Object error where seen (cm)\n")
    rows = [
        [f, _cm(report["target_error_median_m"][f]), _cm(report["target_error_mean_m"][f])]
        for f in report["target_error_median_m"]
    ]
    lines += _table(["estimate", "median", "mean"], rows)
    lines.append(f"PF-UCLT beats every fusion: {'yes' if report['pfuclt_beats_every_fusion'] else 'no'}\n")
    return "\n".join(lines)


def fig3_tables(report: dict) -> str:
    """Fig. 3: mean time per iteration against N, per subexperiment and method, and the fits."""
    rows_in = report["results"]
    methods = report["settings"]["methods"]
    lines = ["**pfuclt-fig3**: time per full iteration, ms (mean over datasets and runs of each run's mean)\n"]
    for sub in sorted({r["subexperiment"] for r in rows_in}):
        occl = next(r["occlusions"] for r in rows_in if r["subexperiment"] == sub)
        lines.append(f"Subexperiment {sub} (occlusions {'on' if occl else 'off'})\n")
        table = []
        for n in sorted({r["robots"] for r in rows_in}):
            cells = [str(n)]
            for m in methods:
                sel = [
                    r["iteration_ms_mean"]
                    for r in rows_in
                    if r["subexperiment"] == sub and r["robots"] == n and r["method"] == m
                ]
                cells.append(_ms(sum(sel) / len(sel) if sel else None))
            table.append(cells)
        lines += _table(["N", *methods], table)
        for m in methods:
            fit = report["fits"].get(f"{sub}/{m}", {})
            if fit.get("slope") is not None:
                lines.append(f"- {m}: {format_linear_fit(fit)}")
        lines.append("")
    return "\n".join(lines)


def fig4_tables(report: dict) -> str:
    """Fig. 4: median (and 75th percentile) robot and object errors against N, per method."""
    methods = report["settings"]["methods"]
    lines = ["**pfuclt-fig4**: median errors (75th percentile), cm; object error where seen\n"]
    table = []
    for entry in report["results"]:
        cells = [str(entry["robots"]), f"{100 * (entry['target_visible_fraction'] or 0):.0f} %"]
        for m in methods:
            e = entry[m]
            cells.append(f"{_cm(e['robot_error_median_m'])} ({_cm(e['robot_error_p75_m'])})")
            cells.append(f"{_cm(e['target_error_median_m'])} ({_cm(e['target_error_p75_m'])})")
            cells.append(_ms(e["iteration_ms_median"]))
        table.append(cells)
    header = ["N", "object seen"]
    for m in methods:
        header += [f"{m} robots", f"{m} object", f"{m} ms/iter"]
    return "\n".join(lines + _table(header, table))


def failures_tables(report: dict) -> str:
    """Figs. 6-9: per failure scenario and number of failed teammates, median errors (cm)."""
    methods = report["settings"]["methods"]
    robots = report["robots"]
    lines = [f"**pfuclt-failures**: robot {report['running_robot']} runs the filter; median errors, cm\n"]
    for scenario, rep in report["scenarios"].items():
        lines.append(f"{scenario} ({rep['figure']})\n")
        table = []
        for failed, sit in rep["situations"].items():
            for m in methods:
                e = sit[m]
                cells = [failed, m, *(_cm(e["robot_error_median_m"][r]) for r in robots)]
                cells.append(_cm(e["target_error_median_m"]))
                after = e.get("robot_error_after_median_m", {})
                cells.append(", ".join(f"{r}: {_cm(v)}" for r, v in after.items()) or "-")
                table.append(cells)
        lines += _table(["failed", "method", *(f"robot {r}" for r in robots), "object", "after recovery"], table)
    return "\n".join(lines)


#: Experiment name (the JSON's stem) -> its Markdown.
TABLES = {
    "fig2": fig2_tables,
    "fig3": fig3_tables,
    "fig4": fig4_tables,
    "failures": failures_tables,
    "robustness": robustness_tables,
}

"""Help texts of ``--method`` that list the installed planners.

The planners are contributed by other packages (:mod:`occtrack.plugins`), so their names are
only known once the registry is loaded, which takes a moment: the list is filled in when argparse
formats the help (``occtrack simulate --help``), not when the parser is built, so that
``occtrack --help`` and every command stay instant. Kept apart from :mod:`occtrack.commands.groups`,
which the PF-UCLT commands import and which must not reach the planner's science.
"""

from __future__ import annotations


class PlannerHelp(str):
    """A help text with ``{planners}`` in it: as a string, the placeholder reads "see --help";
    argparse's ``%`` formatting fills in the comma-separated planner names."""

    def __new__(cls, template: str):
        text = super().__new__(cls, template.replace("{planners}", "the installed planners"))
        text.template = template
        return text

    def __mod__(self, params):
        try:
            from occtrack.sim.planner_registry import planner_names

            names = ", ".join(planner_names())
        except Exception:  # a broken plugin must not break --help; the run names the problem
            names = "the installed planners"
        return str.__mod__(self.template.replace("{planners}", names), params)


def method_help(default: str) -> PlannerHelp:
    """``--method``'s help: the planner names and ``default``."""
    return PlannerHelp(f"planner: {{planners}} (default {default})")

"""Parent commands that several packages add targets to (``bench``, ``experiment``)."""

from __future__ import annotations


def command_group(subparsers, name: str, help: str, metavar: str = "TARGET"):
    """The sub-command list of the parent command ``name`` (``bench``, ``experiment``, ...),
    created by whichever module asks first, so that several modules add targets to one parent."""
    parent = subparsers.choices.get(name)
    if parent is None:
        parent = subparsers.add_parser(name, help=help)
        parent.set_defaults(handler=lambda args: (parent.print_help(), 2)[1])
        parent.occtrack_group = parent.add_subparsers(dest=f"{name}_target", metavar=metavar)
    return parent.occtrack_group


def bench_targets(subparsers):
    """The targets of ``occtrack bench``."""
    return command_group(subparsers, "bench", "benchmarks that print figures (not timed tests)")


def experiment_names(subparsers):
    """The names of ``occtrack experiment``."""
    return command_group(subparsers, "experiment", "the papers' experiments (JSON, Markdown, figures)", metavar="NAME")


def seed(text: str) -> int:
    """argparse type of ``--seed``: a non-negative integer (numpy's seeds are)."""
    import argparse

    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0 (a numpy seed), got {value}")
    return value


def endpoint(text: str) -> str:
    """argparse type of a Zenoh endpoint option: ``<protocol>/<address>``."""
    import argparse
    import re

    if not re.fullmatch(r"[A-Za-z0-9_-]+/\S+", text):
        raise argparse.ArgumentTypeError(f"expected <protocol>/<address>, e.g. tcp/127.0.0.1:7447, got {text!r}")
    return text


def int_list(text: str, option: str) -> list[int]:
    """Comma-separated positive integers of ``option``; an :class:`InputError` otherwise."""
    from occtrack.errors import InputError

    try:
        values = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise InputError(f"{option}: expected comma-separated integers, got {text!r}") from None
    if not values or min(values) < 1:
        raise InputError(f"{option}: expected positive integers, got {text!r}")
    return values


def quiet_option(parser) -> None:
    """``--quiet`` (no progress bar), the one spelling of every command; ``--no-progress`` is
    still accepted for it, without a help line of its own."""
    import argparse

    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.add_argument("--no-progress", dest="quiet", action="store_true", help=argparse.SUPPRESS)

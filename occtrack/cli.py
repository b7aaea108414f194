"""Command-line entry point ``occtrack``.

Each sub-command lives in a small module that exposes ``register(subparsers)``; the
module only imports argparse at import time and defers numpy, CasADi and the rest to the
handler, so that ``occtrack --help`` stays instant. occtrack's own commands are listed
here; the planners' and the services' commands are contributed by their packages through
the entry-point group ``occtrack.commands`` (:mod:`occtrack.plugins`), so this package
imports nothing above it.
"""

from __future__ import annotations

import argparse
import os
import sys

from occtrack.commands import bench_recording, experiment, simulate
from occtrack.errors import InputError
from occtrack.pfuclt import commands as pfuclt_commands
from occtrack.plugins import COMMANDS, contributions

#: occtrack's own command modules, in the order they appear in ``--help``; contributed ones follow.
COMMAND_MODULES = (simulate, experiment, pfuclt_commands, bench_recording)


#: Options whose value is a comma-separated list of numbers that may start with a minus sign
#: (``--field -5,5,-3.5,3.5``). argparse takes such a value for an option and fails with
#: "expected one argument"; :func:`join_negative_values` rewrites ``--field -5,...`` as
#: ``--field=-5,...`` before parsing. Add an option here when its value may be negative.
NEGATIVE_VALUE_OPTIONS = frozenset({"--field"})


def _is_number_list(text: str) -> bool:
    """Whether ``text`` is one number or a comma-separated list of numbers (``inf`` included)."""
    try:
        [float(part) for part in text.split(",")]
    except ValueError:
        return False
    return True


def join_negative_values(argv: list[str], options=NEGATIVE_VALUE_OPTIONS) -> list[str]:
    """``argv`` with every ``OPTION VALUE`` pair of ``options`` whose value starts with ``-`` and is
    a number list joined into ``OPTION=VALUE``; other arguments, and anything after ``--``, unchanged."""
    out: list[str] = []
    i = 0
    while i < len(argv):
        arg = argv[i]
        if arg == "--":
            out.extend(argv[i:])
            break
        if arg in options and i + 1 < len(argv) and argv[i + 1].startswith("-") and _is_number_list(argv[i + 1]):
            out.append(f"{arg}={argv[i + 1]}")
            i += 2
            continue
        out.append(arg)
        i += 1
    return out


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("occtrack")
    except PackageNotFoundError:  # running from a source tree that was never installed
        return "unknown"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="occtrack",
        description="Occlusion-aware multi-robot tracking: MPC planning, PF-UCLT estimation, Zenoh services.",
    )
    parser.add_argument("--version", action="version", version=f"occtrack {_version()}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for module in COMMAND_MODULES:
        module.register(subparsers)
    for ep in contributions(COMMANDS):
        ep.load()(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the command line ``argv`` (default ``sys.argv[1:]``); returns the exit status.

    A closed standard output (``occtrack scenario-keys | head -3``) ends the command quietly
    with status 1, as the Python documentation recommends (note on SIGPIPE in :mod:`signal`)."""
    try:
        return _run(sys.argv[1:] if argv is None else list(argv))
    except BrokenPipeError:
        _stdout_to_devnull()
        return 1


def _run(argv: list[str]) -> int:
    parser = build_parser()
    args = parser.parse_args(join_negative_values(argv))
    if not getattr(args, "handler", None):
        parser.print_help()
        return 2
    try:
        code = int(args.handler(args) or 0)
        sys.stdout.flush()  # a closed pipe shows up here, inside main, not at interpreter exit
        return code
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except InputError as exc:
        print(f"occtrack {args.command}: error: {exc}", file=sys.stderr)
        return 2


def _stdout_to_devnull() -> None:
    """Point file descriptor 1 at os.devnull so that the flush at interpreter exit cannot fail
    again; a stand-in ``sys.stdout`` without a file descriptor (pytest's capture) is left as it is."""
    try:
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):
        return
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, fd)
    finally:
        os.close(devnull)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

"""Command-line entry point ``occtrack``.

Each sub-command lives in a small module that exposes ``register(subparsers)``; the
module only imports argparse at import time and defers numpy, CasADi and the rest to the
handler, so that ``occtrack --help`` stays instant.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from occtrack.errors import InputError

#: Modules that contribute sub-commands, in the order they appear in ``--help``.
COMMAND_MODULES = (
    "occtrack.commands.simulate",
    "occtrack.commands.bench",
    "occtrack.commands.experiment",
    "occtrack.pfuclt.commands",
    "server.commands",
)


def command_group(subparsers, name: str, help: str, metavar: str = "TARGET"):
    """The sub-command list of the parent command ``name`` (``bench``, ``experiment``, ...),
    created by whichever module asks first, so that several modules add targets to one parent."""
    parent = subparsers.choices.get(name)
    if parent is None:
        parent = subparsers.add_parser(name, help=help)
        parent.set_defaults(handler=lambda args: (parent.print_help(), 2)[1])
        parent.occtrack_group = parent.add_subparsers(dest=f"{name}_target", metavar=metavar)
    return parent.occtrack_group


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="occtrack",
        description="Occlusion-aware multi-robot tracking: MPC planning, PF-UCLT estimation, Zenoh services.",
    )
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "handler", None):
        parser.print_help()
        return 2
    try:
        return int(args.handler(args) or 0)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except InputError as exc:
        print(f"occtrack {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

"""``--record FILE.mcap`` and ``--overwrite-record`` of ``occtrack serve planner`` and
``occtrack serve estimator`` (:mod:`server.recording`): the options, their checks before the
service starts, and the line printed at shutdown."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_record_options(parser: argparse.ArgumentParser, what: str) -> None:
    parser.add_argument(
        "--record",
        type=Path,
        default=None,
        metavar="FILE.mcap",
        help=what + "; an existing file is refused unless --overwrite-record",
    )
    parser.add_argument("--overwrite-record", action="store_true", help="replace an existing --record file")


def check_record_option(path: Path | None, overwrite: bool) -> None:
    """What ``serve ... --record`` checks before the service starts: the viz extra (the same
    install line as ``simulate --record``), the name, no existing file unless ``overwrite``."""
    from occtrack.errors import InputError

    if path is None:
        if overwrite:
            raise InputError("--overwrite-record: only with --record")
        return
    from occtrack.recording.available import require_viz

    require_viz("--record")
    from occtrack.recording.sink import check_record_path

    check_record_path(path, overwrite)


def print_recording(started) -> None:
    """The shutdown line of ``--record``: what was written, dropped, or why the file failed."""
    import sys

    recording = started[0].recording if started and started[0].recording is not None else None
    if recording is not None:
        r = recording.recording
        how = f"failed ({r.stats.failed})" if r.failed else "complete"
        print(
            f"recording {r.settings.path}: {how}, {r.stats.recorded} items written, {r.stats.dropped} dropped, "
            f"{r.stats.errors} not recordable",
            file=sys.stderr,
            flush=True,
        )

"""Output folders that lose nothing: a command refuses to write over a previous run unless told
to, and then removes exactly the files that run wrote (never anything else)."""

from __future__ import annotations

import json
from pathlib import Path

from occtrack.errors import InputError

#: The manifest every run-writing command leaves in its folder.
SUMMARY = "summary.json"


def previous_outputs(folder: Path, patterns: tuple[str, ...]) -> list[Path]:
    """Files of an earlier run in ``folder``: its summary, the files it lists under ``figures``
    and ``files``, and those matching ``patterns`` (e.g. ``run_*.csv``)."""
    found: set[Path] = set()
    summary = folder / SUMMARY
    if summary.is_file():
        found.add(summary)
        try:
            listed = json.loads(summary.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            listed = {}
        for key in ("figures", "files"):
            for name in listed.get(key, []) if isinstance(listed, dict) else []:
                path = Path(name) if Path(name).is_absolute() else folder / Path(name).name
                if path.parent.resolve() == folder.resolve() and path.is_file():
                    found.add(path)
    for pattern in patterns:
        found.update(p for p in folder.glob(pattern) if p.is_file())
    return sorted(found)


def prepare_output_folder(
    folder: Path,
    option: str = "--out",
    overwrite: bool = False,
    patterns: tuple[str, ...] = (),
    what: str = "an earlier run",
) -> Path:
    """Create ``folder`` for a new run; an :class:`InputError` naming ``option`` when it is a
    file, cannot be created or written, or holds ``what`` (an earlier run, a dataset: the files
    :func:`previous_outputs` finds) unless ``overwrite``, which first removes those files."""
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise InputError(f"{option}: {folder} is a file, not a folder")
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"{option}: cannot create {folder}: {exc.strerror or exc}") from None
    old = previous_outputs(folder, patterns)
    if old and not overwrite:
        raise InputError(
            f"{option}: {folder} holds {what} ({len(old)} files, e.g. {old[0].name}); "
            "choose another folder or pass --overwrite to replace it"
        )
    probe = folder / ".occtrack-write-test"
    try:
        probe.write_bytes(b"")
        probe.unlink()
        for path in old:
            path.unlink()
    except OSError as exc:
        raise InputError(f"{option}: cannot write in {folder}: {exc.strerror or exc}") from None
    return folder

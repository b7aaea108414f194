"""Sensing kernels compiled to C once and kept on disk.

CasADi's SX virtual machine interprets about 224 + 135 K instructions per measurement with K
occluders; the same function generated as C and compiled with ``cc -O1`` runs 6-8 times
faster on the 2-core machine (bitwise the same results) but takes about a second to compile
per kernel. Kernels depend only on the camera and body model (view, body radius, noise), not
on the team, so a compiled kernel is stored under the hash of its C source and loaded by
later processes in milliseconds.

Where: ``$OCCTRACK_KERNEL_CACHE``, else ``$XDG_CACHE_HOME/occtrack/kernels``, else
``~/.cache/occtrack/kernels``. Without a C compiler (or if compiling fails) the interpreted
kernel is used and a warning says so once.
"""

from __future__ import annotations

import functools
import hashlib
import os
import shutil
import subprocess
import tempfile
import warnings
from pathlib import Path

import casadi as ca


def cache_dir() -> Path:
    explicit = os.environ.get("OCCTRACK_KERNEL_CACHE")
    if explicit:
        return Path(explicit)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "occtrack" / "kernels"


@functools.lru_cache(maxsize=1)
def _compiler() -> str | None:
    return shutil.which(os.environ.get("CC", "cc")) or shutil.which("gcc")


def compiled(function: ca.Function) -> ca.Function:
    """``function`` compiled to C (from the disk cache when it is there), or ``function``
    itself when no compiler is available."""
    compiler = _compiler()
    if compiler is None:
        _warn_once("no C compiler found: sensing kernels run in CasADi's interpreter (6-8x slower)")
        return function
    name = function.name()
    with tempfile.TemporaryDirectory() as scratch:
        source = Path(scratch) / f"{name}.c"
        generator = ca.CodeGenerator(source.name, {"with_header": False})
        generator.add(function)
        generator.generate(scratch + os.sep)
        text = source.read_text()
        digest = hashlib.sha256(text.encode()).hexdigest()[:20]
        directory = cache_dir()
        library = directory / f"{name}_{digest}.so"
        if not library.exists():
            try:
                directory.mkdir(parents=True, exist_ok=True)
                partial = directory / f".{library.name}.{os.getpid()}"
                subprocess.run(
                    [compiler, "-O1", "-shared", "-fPIC", str(source), "-o", str(partial), "-lm"],
                    check=True,
                    capture_output=True,
                    timeout=600,
                )
                partial.replace(library)  # atomic: another process never loads half a file
            except (OSError, subprocess.SubprocessError) as error:
                _warn_once(f"compiling sensing kernels failed ({error}); using CasADi's interpreter")
                return function
    return ca.external(name, str(library))


@functools.cache
def _warn_once(message: str) -> None:
    warnings.warn(message, RuntimeWarning, stacklevel=3)

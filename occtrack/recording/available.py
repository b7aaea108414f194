"""Whether the optional visualisation libraries are installed (the ``viz`` extra)."""

from __future__ import annotations

from occtrack.errors import InputError

#: The one line that says how to get them.
INSTALL_HINT = "pip install 'occtrack[viz]' (the Foxglove SDK and rosbags)"


def require_viz(option: str) -> None:
    """Return if ``foxglove`` and ``rosbags`` import; else an :class:`InputError` naming ``option``
    and the install command, so that a command without them fails in one line."""
    try:
        import foxglove  # noqa: F401
        import rosbags.typesys  # noqa: F401
    except ImportError as exc:
        raise InputError(f"{option}: needs {exc.name}, not installed; install it with {INSTALL_HINT}") from None

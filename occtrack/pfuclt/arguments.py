"""argparse value types shared by the PF-UCLT sub-commands (standard library only)."""

from __future__ import annotations

import argparse
import math


def float_list(count: int | None, what: str, nonnegative: bool = False):
    def parse(text: str) -> tuple[float, ...]:
        try:
            values = tuple(float(v) for v in text.split(","))
        except ValueError:
            raise argparse.ArgumentTypeError(f"{what}: expected comma-separated numbers, got {text!r}") from None
        if count is not None and len(values) != count:
            raise argparse.ArgumentTypeError(f"{what}: expected {count} numbers, got {len(values)}")
        if not all(math.isfinite(v) for v in values):
            raise argparse.ArgumentTypeError(f"{what}: numbers must be finite")
        if nonnegative and any(v < 0 for v in values):
            raise argparse.ArgumentTypeError(f"{what}: numbers must be >= 0 (they scale variances), got {text!r}")
        return values

    return parse


def positive_range(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a distance in m or 'inf', got {text!r}") from None
    if not value > 0:
        raise argparse.ArgumentTypeError("range must be positive")
    return value


def bounded(low: float | None = None, high: float | None = None, *, open_low: bool = False, open_high: bool = False):
    """argparse type of a finite number in [low, high] (``open_low`` / ``open_high``: the bound
    itself excluded); argparse puts the option's name before the message."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
        if low is not None and (value < low or (open_low and value == low)):
            raise argparse.ArgumentTypeError(f"must be {'>' if open_low else '>='} {low:g}, got {value:g}")
        if high is not None and (value > high or (open_high and value == high)):
            raise argparse.ArgumentTypeError(f"must be {'<' if open_high else '<='} {high:g}, got {value:g}")
        return value

    return parse


#: A finite number >= 0 (a std, a rate, a factor that may be zero).
nonnegative = bounded(0.0)
#: A finite number > 0 (a duration, a rate, a distance).
positive = bounded(0.0, open_low=True)
#: A fraction in [0, 1].
fraction = bounded(0.0, 1.0)

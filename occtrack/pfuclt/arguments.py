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

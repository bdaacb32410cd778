"""Argument types the command-line modules share: a bad value is argparse's one-line error."""

from __future__ import annotations

import argparse
import math


def _number_in(low, high, cast, what: str):
    bounds = f"{low}..{high}" if cast is int else f"{low:g}..{high:g}"

    def parse(text: str):
        try:
            v = cast(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what} in {bounds}, got {text!r}") from None
        if not math.isfinite(v) or not low <= v <= high:
            raise argparse.ArgumentTypeError(f"expected {what} in {bounds}, got {text!r}")
        return v

    return parse


def int_in(low: int, high: int):
    """An argparse type: an integer in ``low..high``."""
    return _number_in(low, high, int, "an integer")


def float_in(low: float, high: float):
    """An argparse type: a finite number in ``low..high``."""
    return _number_in(low, high, float, "a number")

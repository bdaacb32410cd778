"""Argument types the command-line modules share: a bad value is argparse's one-line error."""

from __future__ import annotations

import argparse


def int_in(low: int, high: int):
    """An argparse type: an integer in ``low..high``."""
    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer in {low}..{high}, got {text!r}") from None
        if not low <= v <= high:
            raise argparse.ArgumentTypeError(f"expected an integer in {low}..{high}, got {text!r}")
        return v

    return parse


def float_in(low: float, high: float):
    """An argparse type: a finite number in ``low..high``."""
    import math

    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number in {low:g}..{high:g}, got {text!r}") from None
        if not math.isfinite(v) or not low <= v <= high:
            raise argparse.ArgumentTypeError(f"expected a number in {low:g}..{high:g}, got {text!r}")
        return v

    return parse

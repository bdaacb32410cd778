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

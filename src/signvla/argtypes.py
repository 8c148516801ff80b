"""Argument types for the command line: numbers checked where argparse reads them, so a bad
value is one line naming the flag before any work starts (``argument --top: must be an
integer >= 1, got '0'``)."""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable


def finite_float(text: str) -> float:
    """``type=float`` without NaN and infinity: no flag of any command means either, and a NaN
    passes every ``x > 0`` check a config makes."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"invalid number: {text!r}") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
    return v


def int_at_least(minimum: int) -> Callable[[str], int]:
    """An integer flag with a lower bound."""

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"invalid integer: {text!r}") from None
        if v < minimum:
            raise argparse.ArgumentTypeError(f"must be an integer >= {minimum}, got {text!r}")
        return v

    parse.__name__ = f"int>={minimum}"
    return parse


def float_above(minimum: float) -> Callable[[str], float]:
    """A finite number flag that must be greater than ``minimum`` (a duration: > 0)."""

    def parse(text: str) -> float:
        v = finite_float(text)
        if not v > minimum:
            raise argparse.ArgumentTypeError(f"must be a number > {minimum:g}, got {text!r}")
        return v

    parse.__name__ = f"float>{minimum:g}"
    return parse


def float_in(low: float, high: float) -> Callable[[str], float]:
    """A finite number flag in ``[low, high]`` (a probability, a confidence)."""

    def parse(text: str) -> float:
        v = finite_float(text)
        if not low <= v <= high:
            raise argparse.ArgumentTypeError(f"must be in [{low:g}, {high:g}], got {text!r}")
        return v

    parse.__name__ = f"float in [{low:g}, {high:g}]"
    return parse

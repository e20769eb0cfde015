"""Counting the swings of a compliance estimate (tests of chatter, open and closed loop)."""
from __future__ import annotations


def full_swings(x):
    """Swings of an estimate from below 0.25 to above 0.75 or back."""
    n, side = 0, None
    for v in x:
        s = "lo" if v < 0.25 else ("hi" if v > 0.75 else None)
        if s is not None and side is not None and s != side:
            n += 1
        side = s or side
    return n

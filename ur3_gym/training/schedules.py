"""Schedules written as strings in a config, as rl-baselines3-zoo writes them: ``lin_6e-4``.

SB3 calls a schedule with the progress remaining (1 at the start of ``learn``, 0 at its end);
``lin_X`` is ``X * progress_remaining``, a linear decay from X to 0 (rl-zoo3's ``linear_schedule``). The
schedule is a class, not a closure, so that a model saved with it (SB3 pickles its ``learning_rate``) loads
wherever ur3_gym is installed, and it prints as the string it was parsed from.
"""

from __future__ import annotations

import math
import re

__all__ = ["SCHEDULE_KEYS", "LinearSchedule", "is_schedule_text", "parse_schedule", "parse_schedules"]

# Constructor arguments of the SB3 algorithms that take a schedule (their annotations allow a callable).
SCHEDULE_KEYS = ("learning_rate", "clip_range", "clip_range_vf")
_PATTERN = re.compile(r"lin_([-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?)")


class LinearSchedule:
    """``initial * progress_remaining``: from ``initial`` at the start of training down to 0 at its end.

    Args:
        initial: The value at progress remaining 1 (finite, > 0).
    """

    def __init__(self, initial: float) -> None:
        if not (math.isfinite(initial) and initial > 0):
            raise ValueError(f"lin_{initial}: expected a finite number > 0")
        self.initial = float(initial)

    def __call__(self, progress_remaining: float) -> float:
        """The value at ``progress_remaining`` (1 at the start, 0 at the end)."""
        return self.initial * float(progress_remaining)

    def __repr__(self) -> str:
        return f"lin_{self.initial:g}"

    def __eq__(self, other) -> bool:
        return isinstance(other, LinearSchedule) and other.initial == self.initial

    def __hash__(self) -> int:
        return hash(("lin", self.initial))


def is_schedule_text(value) -> bool:
    """Whether ``value`` is a string that looks like a schedule (``lin_...``), well formed or not."""
    return isinstance(value, str) and value.startswith("lin_")


def parse_schedule(text: str) -> LinearSchedule:
    """``lin_X`` -> ``LinearSchedule(X)``.

    Raises:
        ValueError: Not ``lin_`` followed by a positive number.
    """
    match = _PATTERN.fullmatch(text.strip()) if isinstance(text, str) else None
    if match is None:
        raise ValueError(f"schedule {text!r}: expected lin_<number> (e.g. lin_6e-4: linear from 6e-4 down to 0)")
    return LinearSchedule(float(match.group(1)))


def parse_schedules(kwargs: dict) -> dict:
    """``kwargs`` with every schedule string of ``SCHEDULE_KEYS`` replaced by its schedule (a new dict)."""
    out = dict(kwargs)
    for key in SCHEDULE_KEYS:
        if is_schedule_text(out.get(key)):
            out[key] = parse_schedule(out[key])
    return out

"""geometry/removal/time_limit.py — a wall-clock limit that the long removal loops check between rounds.

Every loop of the removal methods is bounded by its rounds; a ``Deadline`` bounds what those
rounds may cost on an input that makes each of them slow (a fragment sunk deep into its
neighbours): the loop checks it once per round and stops with ``TimeLimitExceeded``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass


class TimeLimitExceeded(Exception):
    """A loop passed its ``Deadline``; ``str()`` names the loop."""


@dataclass(frozen=True)
class Deadline:
    """``at`` (time.monotonic seconds) after which ``check`` raises; ``limit_s`` the limit it came from."""

    at: float
    limit_s: float

    @classmethod
    def after(cls, seconds: float) -> Deadline:
        return cls(time.monotonic() + seconds, seconds)

    def check(self, loop: str) -> None:
        """Raise ``TimeLimitExceeded`` naming ``loop`` when the deadline has passed."""
        if time.monotonic() > self.at:
            raise TimeLimitExceeded(f"{loop} passed the {self.limit_s:g} s time limit")


NO_DEADLINE = Deadline(math.inf, math.inf)

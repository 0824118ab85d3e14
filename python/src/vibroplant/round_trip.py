"""Command → state latency: every :class:`~vibroplant.PlantState` echoes the
``sent_at_ns`` of the command it applied, so a controller can time its own
round trip (``CLOCK_MONOTONIC``, the server's clock too)."""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import List

from .schemas import PlantState


@dataclass(frozen=True)
class LatencySummary:
    """Percentiles of the recorded round trips, ns (0 when none were recorded)."""

    count: int
    min_ns: int
    p50_ns: int
    p90_ns: int
    p99_ns: int
    p999_ns: int
    max_ns: int


class RoundTrip:
    """Records command → state latencies: ``record(state)`` on each received state."""

    def __init__(self) -> None:
        self._samples: List[int] = []
        self._last_seq = 0

    def record(self, state: PlantState, now_ns: int | None = None) -> int | None:
        """Records ``now − state.applied_sent_at_ns`` once per applied command;
        returns it, or ``None`` when the state applies no new command."""
        if state.applied_seq == 0 or state.applied_seq == self._last_seq:
            return None
        self._last_seq = state.applied_seq
        latency = (time.monotonic_ns() if now_ns is None else now_ns) - state.applied_sent_at_ns
        self._samples.append(latency)
        return latency

    def reset(self) -> None:
        """Forgets every sample (e.g. at the start of a new reporting period)."""
        self._samples.clear()

    def summary(self) -> LatencySummary:
        """The percentiles of everything recorded since the last reset (nearest rank)."""
        data = sorted(self._samples)
        if not data:
            return LatencySummary(0, 0, 0, 0, 0, 0, 0)

        def rank(q: float) -> int:
            return data[min(len(data) - 1, max(0, int(round(q * len(data) + 0.5)) - 1))]

        return LatencySummary(
            len(data), data[0], rank(0.50), rank(0.90), rank(0.99), rank(0.999), data[-1]
        )

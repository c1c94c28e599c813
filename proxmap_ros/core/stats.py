"""Rolling figures for /diagnostics and benchmark output (latency percentiles, message rates)."""

from __future__ import annotations

import collections
import time

import numpy as np


class LatencyStats:
    """Percentiles over the last ``window`` samples: recent behaviour, bounded memory."""

    def __init__(self, window: int = 200):
        self._samples: collections.deque[float] = collections.deque(maxlen=window)

    def add(self, seconds: float) -> None:
        self._samples.append(float(seconds))

    def __len__(self) -> int:
        return len(self._samples)

    def percentile(self, q: float) -> float:
        if not self._samples:
            return float("nan")
        return float(np.percentile(np.fromiter(self._samples, dtype=np.float64), q))

    def summary_ms(self) -> dict[str, float]:
        return {"p50_ms": 1e3 * self.percentile(50), "p95_ms": 1e3 * self.percentile(95)}


class RateMeter:
    """Events per second over a sliding time window (wall clock, monotonic)."""

    def __init__(self, window_s: float = 5.0, clock=time.monotonic):
        self._window = window_s
        self._clock = clock
        self._times: collections.deque[float] = collections.deque()
        self._start = clock()
        self.total = 0

    def tick(self) -> None:
        now = self._clock()
        self._times.append(now)
        self.total += 1
        self._trim(now)

    def _trim(self, now: float) -> None:
        while self._times and now - self._times[0] > self._window:
            self._times.popleft()

    def rate(self) -> float:
        now = self._clock()
        self._trim(now)
        span = min(self._window, now - self._start)
        return len(self._times) / span if span > 0 else 0.0

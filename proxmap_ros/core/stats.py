"""Rolling figures for /diagnostics and benchmark output (latency percentiles, message rates)."""

from __future__ import annotations

import collections
import time
from typing import Callable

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

    def __init__(self, window_s: float = 5.0, clock: Callable[[], float] = time.monotonic) -> None:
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


class StampGaps:
    """Messages lost in transport, counted from the gaps between header stamps.

    Best-effort transport drops messages without a word, and a reliable queue that overflows
    replaces them; either way the receiver sees only a longer gap between stamps. The expected
    period is learnt (the median of the last ``window`` gaps, once ``min_samples`` are in), and
    a gap of k periods (k >= 2, at least ``tolerance`` periods) means k - 1 messages never came.
    A gap of more than ``max_periods`` periods is an interruption (a sensor restart, a bag
    paused), counted as such and not as loss; a stamp that goes back restarts the estimate.
    """

    def __init__(
        self,
        window: int = 50,
        min_samples: int = 5,
        tolerance: float = 1.5,
        max_periods: int = 100,
    ):
        self._deltas: collections.deque[int] = collections.deque(maxlen=window)
        self._min_samples = min_samples
        self._tolerance = tolerance
        self._max_periods = max_periods
        self._last: int | None = None
        self.lost = 0  # messages estimated lost
        self.gaps = 0  # gaps that lost at least one
        self.interruptions = 0
        # stamps not after the previous one (duplicates, reordering, time going back)
        self.out_of_order = 0

    def restart(self) -> None:
        """The next stamp starts afresh: whatever gap precedes it is nobody's loss (the
        producer was down, or the receiver was not listening)."""
        self._last = None

    def period_ns(self) -> float | None:
        if len(self._deltas) < self._min_samples:
            return None
        return float(np.median(np.fromiter(self._deltas, dtype=np.int64)))

    def add(self, stamp_ns: int) -> int:
        """Record one message's stamp; returns how many messages were lost just before it."""
        stamp_ns = int(stamp_ns)
        last, self._last = self._last, stamp_ns
        if last is None:
            return 0
        delta = stamp_ns - last
        if delta <= 0:
            self.out_of_order += 1
            if delta < 0:
                self._deltas.clear()  # time went back (a bag loop, a simulator reset)
            return 0
        period = self.period_ns()
        if period is None or period <= 0 or delta < self._tolerance * period:
            self._deltas.append(delta)
            return 0
        periods = int(round(delta / period))
        if periods > self._max_periods:
            self.interruptions += 1
            return 0
        missed = max(0, periods - 1)
        self.lost += missed
        self.gaps += missed > 0
        # the period, not the gap, informs the estimate
        self._deltas.append(int(delta / max(1, periods)))
        return missed


class StampAges:
    """How old messages are when they arrive (receive time minus header stamp) over a window: the
    figures of diagnostic_updater's TimeStampStatus. Negative ages are stamps from the future."""

    def __init__(self, window: int = 100):
        self._ages: collections.deque[float] = collections.deque(maxlen=window)

    def add(self, age_s: float) -> None:
        self._ages.append(float(age_s))

    def __len__(self) -> int:
        return len(self._ages)

    def summary(self) -> dict[str, float]:
        if not self._ages:
            return {}
        ages = np.fromiter(self._ages, dtype=np.float64)
        return {"min": float(ages.min()), "p50": float(np.median(ages)), "max": float(ages.max())}

"""Per-geometry tables, cached with their memory and their rebuild cost bounded.

The sensor models and the predictor's resampler precompute everything that depends only on a
message's geometry (a scan's angles, a camera's K and image size, a grid's size and origin), so a
message costs a few array operations. That precomputation is the expensive part: 27 s and 495 MB
for a 200,000-beam scan, 80-180 ms for a 640x480 camera. A publisher whose geometry changes with
every message (a drifting K, jittering scan angles, a misbehaving grid publisher) would pay it per
message and, with a cache bounded by entry count, hold several of the largest tables at once.

``GeometryCache`` bounds both:

- memory, in bytes: least recently used tables are evicted until the cache holds at most
  ``max_bytes``; a table larger than the whole budget is used for its message and not kept;
- work, with a token bucket (``RebuildBudget``): at most ``burst`` new geometries at once and
  ``rebuilds_per_s`` on average. A message that would need a rebuild beyond that is refused with
  ``InputRejected('geometry_churn')``, so a node that is flooded with new geometries keeps its CPU
  for the messages it can serve, and says why it drops the others.

Pure Python; the clock is injectable so tests need no sleeping.
"""

from __future__ import annotations

import collections
import math
import time
from typing import Any, Callable, Hashable, TypeVar, cast

import numpy as np

from .errors import InputRejected

__all__ = ["GeometryCache", "RebuildBudget", "tables_nbytes", "MIB"]

T = TypeVar("T")

MIB = 1 << 20


def tables_nbytes(tables: Any) -> int:
    """Bytes held by the numpy arrays among an object's attributes (or by the object if it has
    ``nbytes``)."""
    if hasattr(tables, "nbytes"):
        return int(tables.nbytes)
    return int(sum(v.nbytes for v in vars(tables).values() if isinstance(v, np.ndarray)))


class RebuildBudget:
    """A token bucket: ``burst`` rebuilds at once, refilled at ``rate_per_s``; inf = no limit."""

    def __init__(
        self,
        rate_per_s: float = math.inf,
        burst: int = 4,
        clock: Callable[[], float] = time.monotonic,
    ):
        if not rate_per_s > 0.0 or burst < 1:
            raise ValueError(
                f"rebuild budget needs rate_per_s > 0 and burst >= 1, got {rate_per_s}, {burst}"
            )
        self.rate_per_s = float(rate_per_s)
        self.burst = int(burst)
        self._clock = clock
        self._tokens = float(burst)
        self._last = clock()

    def take(self) -> bool:
        """Spend one rebuild if the budget allows it."""
        if math.isinf(self.rate_per_s):
            return True
        now = self._clock()
        self._tokens = min(
            float(self.burst), self._tokens + max(0.0, now - self._last) * self.rate_per_s
        )
        self._last = now
        if self._tokens >= 1.0:
            self._tokens -= 1.0
            return True
        return False


class GeometryCache:
    """Least-recently-used tables by geometry key, bounded in bytes, with a rebuild budget.

    ``get(key, build)`` returns the cached tables or builds them; the counters (``builds``,
    ``evictions``, ``uncached``, ``refused``) go onto the owning node's ``/diagnostics``.
    Not thread-safe: each node calls it from its own (serial) callbacks.
    """

    def __init__(
        self,
        max_bytes: int = 256 * MIB,
        rebuilds_per_s: float = math.inf,
        burst: int = 4,
        clock: Callable[[], float] = time.monotonic,
        what: str = "geometry",
    ):
        if max_bytes < 0:
            raise ValueError(f"max_bytes must be >= 0, got {max_bytes}")
        self.max_bytes = int(max_bytes)
        self.budget = RebuildBudget(rebuilds_per_s, burst, clock)
        self.what = what
        self._entries: collections.OrderedDict[Hashable, tuple[Any, int]] = (
            collections.OrderedDict()
        )
        self.nbytes = 0
        self.builds = 0
        self.evictions = 0
        self.uncached = 0  # tables larger than max_bytes: built, used once, not kept
        self.refused = 0  # messages refused because the rebuild budget was spent

    def __len__(self) -> int:
        return len(self._entries)

    def __contains__(self, key: Hashable) -> bool:
        return key in self._entries

    def get(self, key: Hashable, build: Callable[[], T]) -> T:
        hit = self._entries.get(key)
        if hit is not None:
            self._entries.move_to_end(key)
            # one key is always built by the same caller, so its entry holds that build's type
            return cast(T, hit[0])
        if not self.budget.take():
            self.refused += 1
            raise InputRejected(
                "geometry_churn",
                f"a new {self.what} needs its tables rebuilt, but "
                f"{self.builds} were built already and the rebuild budget "
                f"({self.budget.rate_per_s:g}/s, burst {self.budget.burst}) is spent: the "
                f"{self.what} changes with nearly every message",
            )
        tables = build()
        self.builds += 1
        size = tables_nbytes(tables)
        if size > self.max_bytes:
            self.uncached += 1
            return tables
        self._entries[key] = (tables, size)
        self.nbytes += size
        while self.nbytes > self.max_bytes:
            _, (_, freed) = self._entries.popitem(last=False)
            self.nbytes -= freed
            self.evictions += 1
        return tables

    def clear(self) -> None:
        self._entries.clear()
        self.nbytes = 0

    def figures(self, prefix: str) -> dict[str, Callable[[], str]]:
        """Diagnostics values (callables, read at publish time) under ``prefix``."""
        return {
            f"{prefix}.entries": lambda: str(len(self._entries)),
            f"{prefix}.mib": lambda: f"{self.nbytes / MIB:.1f}",
            f"{prefix}.builds": lambda: str(self.builds),
            f"{prefix}.evictions": lambda: str(self.evictions),
        }

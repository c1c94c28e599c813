"""Time that jumps: a looped bag with ``--clock``, a simulator reset, a clock set by hand.

Every node keeps history keyed by time (the governor's odometry, grid memory and ramp; the
mapper's camera-info matching; the predictor's mailbox). After time jumps back, that history
lies in the future and nothing newer can displace it, so a node that kept it would wait for ever.
Two signals say time jumped: the node's clock (rclpy's jump callbacks, ``ros.time_jumps``), and
a stream's header stamps going back by more than a tolerance, which catches a publisher whose
clock jumped while ours did not. Both lead to the same reset. Pure Python.
"""

from __future__ import annotations

from dataclasses import dataclass

#: how far stamps may go back before time counts as jumped (reordered messages stay below it)
BACKWARD_TOLERANCE_S = 0.5
#: a forward step of the clock larger than this is a jump too (a paused simulator resumed)
FORWARD_JUMP_S = 5.0


@dataclass
class StampJumpDetector:
    """Watches one stream's header stamps for a step back larger than ``tolerance_s``."""

    tolerance_s: float = BACKWARD_TOLERANCE_S
    last_ns: int | None = None
    jumps: int = 0

    def observe(self, stamp_ns: int) -> float | None:
        """Record a stamp; the jump in seconds (negative) if it went back too far, else None."""
        last, self.last_ns = self.last_ns, int(stamp_ns)
        if last is None or last - stamp_ns <= self.tolerance_s * 1e9:
            if last is not None and stamp_ns < last:
                self.last_ns = last  # a late message: keep the newest stamp seen
            return None
        self.jumps += 1
        return (stamp_ns - last) * 1e-9

    def reset(self) -> None:
        self.last_ns = None

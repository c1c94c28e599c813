"""A clock that jumps back (``replay --clock --loop``, a simulator reset) must not stop the robot
for good: after each jump the chain forgets what it kept by time and drives again.

Through real processes: the composed chain on simulated time, the bundled laser bag replayed
twice with ``/clock`` (so time jumps back by the bag's length once), and this test watching
``/clock`` and ``proxmap/speed_scale``.
"""

from __future__ import annotations

import subprocess
import sys
import time

from conftest import REPO, NodeProcess, executable, spin_until
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float32

#: the governor's grid_timeout (1 s) plus the second the issue allows for fresh inputs
RECOVERY_S = 2.0


def test_the_scale_recovers_after_the_clock_jumps_back(ros_node):
    chain = NodeProcess(
        "python",
        extra_args=["-m", "proxmap_ros.nodes.composition", "--input", "scan"],
        params={"use_sim_time": True},
        remaps={"cmd_vel_in": "/cmd_vel_nav"},
    )
    chain.args[0] = sys.executable
    scales: list[tuple[float, float]] = []
    jumps: list[float] = []
    last_clock = [None]

    def on_clock(msg: Clock) -> None:
        t = msg.clock.sec + 1e-9 * msg.clock.nanosec
        if last_clock[0] is not None and t < last_clock[0] - 1.0:
            jumps.append(time.monotonic())
        last_clock[0] = t

    reliable = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    ros_node.create_subscription(Clock, "/clock", on_clock, 100)
    ros_node.create_subscription(
        Float32,
        "proxmap/speed_scale",
        lambda m: scales.append((time.monotonic(), m.data)),
        reliable,
    )
    try:
        replay = subprocess.Popen(
            [
                executable("proxmap"),
                "replay",
                str(REPO / "bags" / "sim_living_scan"),
                "--clock",
                "--loop",
                "2",
                "--rate",
                "1",
                "--wait",
                "/scan",
                "--timeout",
                "90",
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        spin_until(ros_node, lambda: replay.poll() is not None, timeout=120.0)
        out = replay.communicate(timeout=10)[0]
        assert replay.returncode == 0, out[-2000:]
    finally:
        log = chain.stop()
    assert jumps, "the replay never jumped the clock back"
    jump = jumps[0]
    before = [s for t, s in scales if jump - 3.0 <= t < jump]
    assert before and max(before) >= 0.5, f"the chain never drove before the jump: {before}"
    after = [(t - jump, s) for t, s in scales if t >= jump]
    back = next((dt for dt, s in after if s >= 0.5 and dt > 0.0), None)
    assert back is not None and back <= RECOVERY_S, (
        f"scale not back within {RECOVERY_S} s of the jump: {after[:40]}\n{log[-3000:]}"
    )
    late = [s for dt, s in after if dt > RECOVERY_S + 1.0]
    assert late and sum(late) / len(late) >= 0.5, f"the second loop did not drive: {late}"
    assert "the clock jumped back" in log

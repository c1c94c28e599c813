"""Faults while the robot drives: the predictor frozen (SIGSTOP), resumed
(SIGCONT), killed (SIGKILL) and restarted, with the speed governor running and a controller
sending commands at 20 Hz. The governor must reach zero within its grid_timeout (plus a margin
for a loaded machine), send nothing but zero while it is blind, and drive again once fresh grids
come. The measured times are printed (run with -s); they are figures, not assertions, except
for the generous bound on the time to zero.
"""

from __future__ import annotations

import os
import signal
import time

import numpy as np
from conftest import spin_until, wait_for_publishers, wait_for_subscribers
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped, Twist
from nav_msgs.msg import OccupancyGrid, Path
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Header

from proxmap_ros.core.grid import PROXIMAL_GRID as G
from proxmap_ros.core.grid import encode_counts
from proxmap_ros.ros.grid_msgs import grid_msg

GRID_TIMEOUT = 0.5
#: margin on top of grid_timeout for the time to zero: the 20 Hz command period, the 10 Hz grid
#: period and scheduling on a loaded 2-core CI machine
MARGIN_S = 1.5
CMD = (0.5, 0.4)


class Drive:
    """The test's side: a mapper's grids at 10 Hz and a controller's commands at 20 Hz, paced by
    the monotonic clock; the governor's commands recorded with their arrival times."""

    def __init__(self, node, ns: str):
        self.node = node
        reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self.grid_pub = node.create_publisher(OccupancyGrid, f"{ns}/proxmap/observed", reliable)
        self.cmd_pub = node.create_publisher(Twist, f"{ns}/cmd_vel_in", reliable)
        self.plan_pub = node.create_publisher(Path, f"{ns}/plan", reliable)
        self.out: list[tuple[float, float]] = []  # (arrival, linear.x)
        node.create_subscription(
            Twist,
            f"{ns}/cmd_vel",
            lambda m: self.out.append((time.monotonic(), m.linear.x)),
            reliable,
        )
        self.diagnostics: dict[str, dict[str, str]] = {}
        node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 20)
        # every cell sensed free, ten points each: free confidence 100 everywhere, full speed
        self.wire = encode_counts(np.full(G.shape, -10, np.int8))
        self.plan = Path(header=Header(frame_id="base_link"))
        for k in range(40):
            p = PoseStamped(header=self.plan.header)
            p.pose.position.x, p.pose.orientation.w = 0.1 * k, 1.0
            self.plan.poses.append(p)
        self.tick = 0
        self.grids = True

    def _on_diag(self, msg):
        for s in msg.status:
            self.diagnostics[s.name] = {kv.key: kv.value for kv in s.values}

    def step(self) -> None:
        if self.grids and self.tick % 2 == 0:
            self.grid_pub.publish(
                grid_msg(
                    self.wire,
                    G,
                    Header(stamp=self.node.get_clock().now().to_msg(), frame_id="base_link"),
                )
            )
        if self.tick % 10 == 0:
            self.plan_pub.publish(self.plan)
        cmd = Twist()
        cmd.linear.x, cmd.angular.z = CMD
        self.cmd_pub.publish(cmd)
        self.tick += 1

    def until(self, predicate, timeout: float) -> float | None:
        """Drive at 20 Hz until ``predicate()``; the monotonic time it first held, or None."""
        start = time.monotonic()
        k = 0
        while time.monotonic() - start < timeout:
            self.step()
            k += 1
            spin_until(
                self.node, lambda: time.monotonic() >= start + 0.05 * k, timeout=1.0, step=0.01
            )
            if predicate():
                return time.monotonic()
        return None

    def first_since(self, t0: float, test) -> float | None:
        for t, vx in self.out:
            if t >= t0 and test(vx):
                return t
        return None


def test_the_governor_stops_when_the_predictor_freezes_or_dies_and_drives_again_after(
    start_node, ros_node
):
    pid = os.getpid()
    ns = f"/faults_{pid}"
    predictor_args = dict(
        params={"device": "cpu", "threads": 1}, remaps={"__ns": ns, "__node": f"predictor_{pid}"}
    )
    predictor = start_node("predictor", **predictor_args)
    governor = start_node(
        "speed_governor",
        params={
            "grid_timeout": GRID_TIMEOUT,
            "max_scale_increase_rate": 1000.0,
            "max_scale_decrease_rate": 1000.0,
        },
        remaps={"__ns": ns, "__node": f"speed_governor_{pid}"},
    )
    drive = Drive(ros_node, ns)
    assert wait_for_subscribers(ros_node, drive.cmd_pub, timeout=60.0)
    assert wait_for_subscribers(ros_node, drive.grid_pub, timeout=60.0), predictor.stop()
    assert wait_for_publishers(ros_node, f"{ns}/cmd_vel", timeout=30.0)
    moving = lambda vx: abs(vx - CMD[0]) < 1e-6  # noqa: E731
    assert drive.until(lambda: drive.out and moving(drive.out[-1][1]), 60.0), drive.out[-3:]
    figures = {}

    def blind_phase(name: str, fault) -> float:
        """Apply ``fault``; the governor must reach zero in time and then send only zeros."""
        t_fault = time.monotonic()
        fault()
        t_zero = drive.until(
            lambda: drive.first_since(t_fault, lambda vx: vx == 0.0) is not None,
            GRID_TIMEOUT + 10.0,
        )
        assert t_zero is not None, f"{name}: cmd_vel never reached zero"
        t_zero = drive.first_since(t_fault, lambda vx: vx == 0.0)
        figures[f"{name}: time to zero"] = t_zero - t_fault
        held = drive.until(lambda: False, 1.5)  # blind for a while longer: nothing but zeros
        assert held is None
        assert all(vx == 0.0 for t, vx in drive.out if t > t_zero), f"{name}: moved while blind"
        return t_fault

    def recover(name: str, t_from: float, timeout: float) -> None:
        t = drive.until(lambda: drive.first_since(t_from, moving) is not None, timeout)
        assert t is not None, f"{name}: the governor never drove again"
        figures[f"{name}: time to recover"] = drive.first_since(t_from, moving) - t_from

    # frozen: the predictor stops mid-stream, its input queue fills and overflows
    blind_phase("SIGSTOP", lambda: os.kill(predictor.proc.pid, signal.SIGSTOP))
    t_cont = time.monotonic()
    os.kill(predictor.proc.pid, signal.SIGCONT)
    recover("SIGCONT", t_cont, 20.0)
    # what the transport did with the grids sent while it was frozen, as the predictor counts it
    # from their stamps: on one machine Fast DDS's shared memory usually keeps
    # the backlog, which then arrives stale and is refused by its stamps; a figure, not a check
    name = f"predictor_{pid}"
    assert drive.until(lambda: "topic.observed.lost" in drive.diagnostics.get(name, {}), 10.0)
    figures["SIGSTOP: grids the predictor counts as lost in transport"] = int(
        drive.diagnostics[name]["topic.observed.lost"]
    )

    # dead: killed without a word, then started again
    blind_phase(
        "SIGKILL", lambda: (os.kill(predictor.proc.pid, signal.SIGKILL), predictor.proc.wait(10))
    )
    t_restart = time.monotonic()
    start_node("predictor", **predictor_args)
    recover("restart", t_restart, 90.0)

    print(
        "\nfault figures (grid_timeout %.1f s, commands at 20 Hz, grids at 10 Hz):" % GRID_TIMEOUT
    )
    for key, value in figures.items():
        print(f"  {key}: {value:.2f} s" if isinstance(value, float) else f"  {key}: {value}")
    for key in ("SIGSTOP: time to zero", "SIGKILL: time to zero"):
        assert figures[key] <= GRID_TIMEOUT + MARGIN_S, figures
    # the governor said why it stopped, once per 5 s, not only on /diagnostics
    log = governor.stop()
    assert "(stale): the last free-confidence grid arrived" in log and "Traceback" not in log, log[
        -2000:
    ]

"""The sim robot's loop in simulated time, as plain numbers (no rclpy).

Each timer tick of the ``sim_robot`` node asks ``LockStep.tick`` what to do now: publish a sensor
frame, replan, publish the controller's command, step the base by one control period, or finish.
With ``lock_step`` the simulated clock waits, after each sensor frame, until the chain's
``free_confidence`` grid for that frame has arrived, and after each command until the governor has
answered. A slow CPU then changes the wall time of a run but not its outcome. A wait that lasts
longer than ``wait_timeout_s`` of wall time gives up (counted in ``timeouts``), so that a chain
that has died cannot hang the run. Free-running, the base steps with the latest answer the
governor has sent (before the first, a stop) and nothing waits.

``FrameQueue`` pairs the grids that come back with the poses their frames were sensed at.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Generic, TypeVar

Grid = TypeVar("Grid")
Pose = tuple[float, float, float]

#: how long a frame's pose is kept waiting for its grids [ns] (simulated time)
POSE_KEEP_NS = 5_000_000_000


@dataclass(frozen=True)
class LockStepSettings:
    control_period_ns: int  # one base step
    sensor_period_ns: int
    replan_period_ns: int
    time_limit_s: float  # simulated seconds before the run ends as a timeout
    lock_step: bool = True
    wait_timeout_s: float = 5.0  # wall seconds a lock-step wait lasts at most

    @classmethod
    def of_rates(
        cls,
        control_rate: float,
        sensor_rate: float,
        replan_period: float,
        time_limit: float,
        lock_step: bool = True,
        wait_timeout: float = 5.0,
    ) -> LockStepSettings:
        """Settings from rates [Hz] and periods [s], as the node's parameters give them."""
        return cls(
            control_period_ns=int(round(1e9 / control_rate)),
            sensor_period_ns=int(round(1e9 / sensor_rate)),
            replan_period_ns=int(round(1e9 * replan_period)),
            time_limit_s=time_limit,
            lock_step=lock_step,
            wait_timeout_s=wait_timeout,
        )


@dataclass(frozen=True)
class Tick:
    """What to do on one tick, in this order; nothing at all while waiting."""

    stamp_ns: int = 0  # simulated time of the sensor frame, plan and command below
    sense: bool = False  # render and publish a sensor frame
    replan: bool = False  # feed the complete frames to the planner, publish a plan
    command: bool = False  # publish the controller's command
    advance: tuple[float, float] | None = None  # step the base one control period with (v, w)
    finish: str | None = None  # the run is over: "success" or "timeout"


@dataclass
class FrameQueue(Generic[Grid]):
    """Sensor frames by stamp: the pose each was sensed at, and the grids the chain returned."""

    poses: dict[int, Pose] = field(default_factory=dict)
    observed: dict[int, Grid] = field(default_factory=dict)
    predicted: dict[int, Grid] = field(default_factory=dict)
    confidence: set[int] = field(default_factory=set)

    def sensed(self, stamp_ns: int, pose: Pose) -> None:
        self.poses[stamp_ns] = pose

    def complete(self, now_ns: int) -> list[tuple[Pose, Grid, Grid | None]]:
        """(pose, observed, predicted or None) of every frame whose observed grid has arrived,
        oldest first, each once. A frame whose confidence grid came without its predicted one
        waits: the predicted grid is still on its way. Poses older than ``POSE_KEEP_NS`` are
        dropped."""
        out = []
        for stamp in sorted(self.observed):
            pose = self.poses.get(stamp)
            if pose is None:
                continue
            if stamp not in self.predicted and stamp in self.confidence:
                continue
            out.append((pose, self.observed.pop(stamp), self.predicted.pop(stamp, None)))
        for stamp in [s for s in self.poses if s < now_ns - POSE_KEEP_NS]:
            self.poses.pop(stamp, None)
        return out


class LockStep:
    """The loop's state: the simulated clock, what is due, and what it waits for."""

    def __init__(self, settings: LockStepSettings):
        self.settings = settings
        self.t_ns = 0  # the simulated clock
        self.next_sensor_ns = 0
        self.next_replan_ns = 0
        self.waiting_grid: int | None = None  # stamp of the frame whose confidence is awaited
        self.waiting_cmd = False
        self.wait_started = 0.0
        self.cmd: tuple[float, float] | None = None  # the governor's answer to the last command
        self.done = False
        self.timeouts = 0
        self.frames: FrameQueue = FrameQueue()

    def command_received(self, v: float, w: float) -> None:
        self.cmd = (float(v), float(w))

    def finish(self) -> None:
        """End the run from outside (a collision): every later tick waits."""
        self.done = True

    def tick(self, wall_s: float, pose: Pose, reached: bool) -> Tick:
        """What to do now, at wall time ``wall_s`` [s], with the robot at ``pose`` and
        ``reached`` whether that is at the goal."""
        s = self.settings
        if self.done:
            return Tick(self.t_ns)
        if self.waiting_grid is not None:
            if self.waiting_grid not in self.frames.confidence and not self._gave_up(wall_s):
                return Tick(self.t_ns)
            self.waiting_grid = None
        if self.waiting_cmd:
            if self.cmd is None and not self._gave_up(wall_s):
                return Tick(self.t_ns)
            self.waiting_cmd = False
            return self._advance(Tick(self.t_ns))
        if reached:
            self.done = True
            return Tick(self.t_ns, finish="success")
        if self.t_ns >= s.time_limit_s * 1e9:
            self.done = True
            return Tick(self.t_ns, finish="timeout")
        sense = self.t_ns >= self.next_sensor_ns
        if sense:
            self.frames.sensed(self.t_ns, pose)
            self.next_sensor_ns += s.sensor_period_ns
            if s.lock_step:
                self.waiting_grid = self.t_ns
                self.wait_started = wall_s
                return Tick(self.t_ns, sense=True)
        replan = self.t_ns >= self.next_replan_ns
        if replan:
            self.next_replan_ns += s.replan_period_ns
        step = Tick(self.t_ns, sense=sense, replan=replan, command=True)
        if s.lock_step:
            self.cmd = None
            self.waiting_cmd = True
            self.wait_started = wall_s
            return step
        return self._advance(step)

    def _advance(self, step: Tick) -> Tick:
        v, w = self.cmd or (0.0, 0.0)
        self.t_ns += self.settings.control_period_ns
        return Tick(step.stamp_ns, step.sense, step.replan, step.command, (v, w))

    def _gave_up(self, wall_s: float) -> bool:
        if wall_s - self.wait_started > self.settings.wait_timeout_s:
            self.timeouts += 1
            return True
        return False

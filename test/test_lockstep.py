"""The sim robot's lock-step loop (proxmap_ros.sim.lockstep), driven with plain numbers: what is
due when, what it waits for, when it gives up waiting, and how frames meet their grids."""

from __future__ import annotations

import pytest

from proxmap_ros.sim.lockstep import POSE_KEEP_NS, FrameQueue, LockStep, LockStepSettings, Tick

POSE = (1.0, 2.0, 0.5)
MS = 1_000_000


def _loop(lock_step: bool = True, time_limit: float = 120.0, wait_timeout: float = 5.0):
    """20 Hz control, 10 Hz sensor frames, a plan every 0.5 s."""
    return LockStep(
        LockStepSettings.of_rates(20.0, 10.0, 0.5, time_limit, lock_step, wait_timeout)
    )


def test_settings_from_rates_are_periods_in_nanoseconds():
    s = LockStepSettings.of_rates(20.0, 10.0, 0.5, 60.0, True, 2.0)
    assert (s.control_period_ns, s.sensor_period_ns, s.replan_period_ns) == (
        50 * MS,
        100 * MS,
        500 * MS,
    )
    assert s.time_limit_s == 60.0 and s.wait_timeout_s == 2.0 and s.lock_step


def test_lock_step_waits_for_the_grid_of_each_frame_then_for_the_governor():
    loop = _loop()
    assert loop.tick(0.0, POSE, False) == Tick(0, sense=True)
    assert loop.frames.poses == {0: POSE}
    assert loop.tick(0.1, POSE, False) == Tick(0)  # no confidence grid for frame 0 yet
    loop.frames.confidence.add(0)
    assert loop.tick(0.2, POSE, False) == Tick(0, replan=True, command=True)
    assert loop.tick(0.3, POSE, False) == Tick(0)  # the governor has not answered
    loop.command_received(0.4, -0.1)
    assert loop.tick(0.4, POSE, False) == Tick(0, advance=(0.4, -0.1))
    assert loop.t_ns == 50 * MS
    # the next control step: no sensor frame, no plan due; a command, then its answer
    assert loop.tick(0.5, POSE, False) == Tick(50 * MS, command=True)
    assert loop.tick(0.6, POSE, False) == Tick(50 * MS)
    loop.command_received(0.2, 0.0)
    assert loop.tick(0.7, POSE, False) == Tick(50 * MS, advance=(0.2, 0.0))
    assert loop.timeouts == 0


def test_an_old_answer_does_not_count_for_a_new_command():
    loop = _loop()
    loop.tick(0.0, POSE, False)
    loop.frames.confidence.add(0)
    loop.command_received(0.3, 0.0)  # arrives before the command it would answer
    assert loop.tick(0.1, POSE, False).command
    assert loop.tick(0.2, POSE, False) == Tick(0)


def _drive(loop: LockStep, ticks: int) -> list[Tick]:
    """Answer every frame and command at once; the ticks that did something."""
    out = []
    for k in range(ticks):
        step = loop.tick(float(k), POSE, False)
        if step.sense:
            loop.frames.confidence.add(step.stamp_ns)
        if step.command:
            loop.command_received(0.1, 0.0)
        if step != Tick(step.stamp_ns):
            out.append(step)
    return out


def test_frames_and_plans_come_on_their_own_schedules():
    loop = _loop()
    steps = _drive(loop, 60)
    sensed = [s.stamp_ns // MS for s in steps if s.sense]
    planned = [s.stamp_ns // MS for s in steps if s.replan]
    assert sensed[:4] == [0, 100, 200, 300]
    assert planned[:3] == [0, 500, 1000]
    advanced = [s for s in steps if s.advance is not None]
    assert all(s.advance == (0.1, 0.0) for s in advanced)
    assert loop.t_ns == len(advanced) * 50 * MS


@pytest.mark.parametrize("waiting_for", ["grid", "command"])
def test_a_wait_gives_up_after_the_wall_timeout_and_counts_it(waiting_for):
    loop = _loop(wait_timeout=2.0)
    loop.tick(10.0, POSE, False)
    if waiting_for == "command":
        loop.frames.confidence.add(0)
        assert loop.tick(10.0, POSE, False).command
    assert loop.tick(12.0, POSE, False) == Tick(0)  # 2.0 s is not longer than the timeout
    step = loop.tick(12.5, POSE, False)
    assert step != Tick(0) and loop.timeouts == 1
    if waiting_for == "command":
        assert step == Tick(0, advance=(0.0, 0.0))  # no answer: the base gets a stop


def test_reaching_the_goal_finishes_once_and_then_nothing_happens():
    loop = _loop()
    loop.tick(0.0, POSE, False)
    loop.frames.confidence.add(0)
    assert loop.tick(0.1, POSE, True) == Tick(0, finish="success")
    assert loop.done
    assert loop.tick(0.2, POSE, True) == Tick(0)
    assert loop.tick(0.3, POSE, False) == Tick(0)


def test_the_time_limit_ends_the_run_as_a_timeout():
    loop = _loop(time_limit=0.1)
    steps = _drive(loop, 20)
    assert steps[-1] == Tick(100 * MS, finish="timeout")
    assert loop.done and loop.t_ns == 100 * MS


def test_a_finish_from_outside_stops_the_loop():
    loop = _loop()
    loop.finish()
    assert loop.tick(0.0, POSE, False) == Tick(0)


def test_free_running_never_waits_and_drives_with_the_latest_answer():
    loop = _loop(lock_step=False)
    step = loop.tick(0.0, POSE, False)
    assert step == Tick(0, sense=True, replan=True, command=True, advance=(0.0, 0.0))
    assert loop.t_ns == 50 * MS
    loop.command_received(0.3, 0.1)
    assert loop.tick(0.0, POSE, False) == Tick(50 * MS, command=True, advance=(0.3, 0.1))
    assert loop.tick(0.0, POSE, False).advance == (0.3, 0.1)  # no new answer: the last one
    assert loop.t_ns == 150 * MS


def test_a_frame_is_fed_once_with_its_predicted_grid():
    q: FrameQueue = FrameQueue()
    q.sensed(0, POSE)
    q.observed[0] = "observed-0"
    q.confidence.add(0)
    assert q.complete(0) == []  # confidence came first: the predicted grid is on its way
    q.predicted[0] = "predicted-0"
    assert q.complete(0) == [(POSE, "observed-0", "predicted-0")]
    assert q.complete(0) == []


def test_a_frame_without_a_completion_is_fed_alone_oldest_first():
    q: FrameQueue = FrameQueue()
    for stamp in (200, 100):
        q.sensed(stamp, (float(stamp), 0.0, 0.0))
        q.observed[stamp] = f"observed-{stamp}"
    q.observed[300] = "observed-300"  # a grid for a frame this robot never sensed
    got = q.complete(300)
    assert got == [
        ((100.0, 0.0, 0.0), "observed-100", None),
        ((200.0, 0.0, 0.0), "observed-200", None),
    ]
    assert list(q.observed) == [300]


def test_old_poses_are_dropped():
    q: FrameQueue = FrameQueue()
    q.sensed(0, POSE)
    q.sensed(POSE_KEEP_NS, POSE)
    q.complete(POSE_KEEP_NS)
    assert list(q.poses) == [0, POSE_KEEP_NS]
    q.complete(POSE_KEEP_NS + 1)
    assert list(q.poses) == [POSE_KEEP_NS]

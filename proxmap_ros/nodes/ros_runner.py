"""Episodes through the real nodes: a robot -> occupancy_mapper -> predictor -> speed_governor.

Two robots (``MOTIONS``):

- ``paper`` (default): the offline runner's own loop and robot (``nodes.paper_robot``: 20 cm
  moves, turns on the spot), asking the nodes for every grid and every move's speed; it checks
  that the nodes compute what the Table III runs measure;
- ``continuous``: ``nodes.sim_robot``, a robot as a real one runs: 10 Hz sensing, replanning every
  0.5 s, steering while it drives, acceleration limits. It checks the chain on a moving robot; its
  times are not the offline runner's (another robot), only its outcomes compare.

All four nodes run in one process, each on its own executor thread (``PerNodeExecutors``, as
``proxmap demo`` and ``nodes/composition.py`` run the chain), in a private rclpy context so that
episodes do not see each other's messages. The governor runs on the sim robot's ``/clock`` and
the sim robot waits for the chain (lock-step), so the run is as slow as the CPU needs but the
robot's time is simulated. The SCT uses the episode's l_i from the offline reference run.
"""

from __future__ import annotations

import contextlib
import json
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterator

from ..nav.episode import Episode, NavParams
from ..nav.methods import method as method_of

ROS_METHODS = ("proxmap", "proxmap-laser")
MOTIONS = ("paper", "continuous")


@dataclass
class RosResult:
    method: str
    episode: int
    success: bool
    collision: bool
    time: float
    distance: float
    sct: float
    reference_time: float
    wall_s: float
    state: str
    min_gap: float
    timeouts: int


def node_parameters(
    m, ep: Episode, params: NavParams, world_file: str | None = None, motion: str = "continuous"
) -> dict[str, dict]:
    """Each node's parameters for one episode: the input's chain defaults (``inputs.py``), and
    every navigation setting a node has a parameter for, forwarded through the nodes' tables.
    The paper robot's governor answers one command per move (``paper_governor_settings``).

    The laser chain keeps every beam (``inputs.LASER_FOV_DEG``), as the offline runner maps the
    sim robot's 90 degree scans (``CollectionParams.laser_model``: no crop), so both runners see
    the same grid (``test_nav_ros``)."""
    from ..core.completion import CONFIDENCE_PARAMETERS
    from ..core.governor import GOVERNOR_PARAMETERS, GovernorSettings
    from ..inputs import profile
    from ..nav.methods import model_file

    scan = m.sensor == "laser"
    chain = profile("scan" if scan else "depth").chain_defaults(
        model=str(model_file(m.model, params.models_dir))
    )
    governor = GovernorSettings(
        law=params.law,
        rates=params.rates,
        memory_time=params.memory_time,
        # the offline runner turns on the spot at full rate (rotation time is its own
        # parameter); the node's default scale_angular=true slows a turn towards min_scale,
        # because the plan behind a turning robot lies in unknown cells (docs/navigation.md)
        scale_angular=False,
    )
    governor_node: dict = {"use_sim_time": True}
    if motion == "paper":
        from .paper_robot import paper_governor_settings

        governor = paper_governor_settings(governor)
        governor_node["cmd_vel_type"] = "twist_stamped"
    return {
        "occupancy_mapper": chain["occupancy_mapper"],
        "predictor": {
            **chain["predictor"],
            **CONFIDENCE_PARAMETERS.values_of(params.mapping),
            "device": "cpu",
            "threads": 1,
        },
        "speed_governor": {**governor_node, **GOVERNOR_PARAMETERS.values_of(governor)},
        "sim_robot": {
            "domain": ep.domain,
            "room": ep.room,
            "world_file": world_file or "",
            "start_x": ep.start[0],
            "start_y": ep.start[1],
            "start_yaw": ep.yaw,
            "goal_x": ep.goal[0],
            "goal_y": ep.goal[1],
            "input": "scan" if scan else "depth",
            # straight into the governor (no launch remapping here)
            "command_topic": "cmd_vel_in",
            "max_speed": params.max_speed,
            "max_angular_speed": params.rotation_speed,
            "time_limit": 2.5 * params.s_max * params.step / params.max_speed,
        },
    }


def episode_world_file(ep: Episode, params: NavParams, folder: Path) -> str:
    """The episode's world (its room and its own low obstacles) as a world JSON in ``folder``,
    for the sim_robot node's ``world_file``: the offline runner's room, primitive for primitive."""
    from ..nav.low_obstacles import episode_room
    from ..sim.world_file import world_description

    world = episode_room(ep.domain, ep.room, ep.obstacles, params).world
    path = folder / f"episode_{ep.index:03d}_world.json"
    path.write_text(json.dumps(world_description(world)))
    return str(path)


def with_overrides(p: dict[str, dict], overrides: dict[str, dict] | None) -> dict[str, dict]:
    """Node parameters with ``overrides`` (node -> name -> value) laid over them."""
    for node, values in (overrides or {}).items():
        p.setdefault(node, {}).update(values)
    return p


def chain_nodes(context, p: dict[str, dict]) -> list:
    """The three shipped nodes in ``context`` with their parameters from ``p``: mapper,
    predictor, governor (last)."""
    from .occupancy_mapper import OccupancyMapperNode
    from .predictor import PredictorNode
    from .speed_governor import SpeedGovernor

    return [
        OccupancyMapperNode(context=context, parameter_overrides=p["occupancy_mapper"]),
        PredictorNode(context=context, parameter_overrides=p["predictor"]),
        SpeedGovernor(context=context, parameter_overrides=p["speed_governor"]),
    ]


@contextlib.contextmanager
def running(domain_id: int | None, build: Callable[[Any], list]) -> Iterator[tuple[list, Any]]:
    """A private rclpy context (so that episodes do not hear each other) holding the nodes
    ``build(context)`` makes, each spinning on its own thread; yields (nodes, spin thread) and
    on exit stops them and destroys them and the context."""
    import rclpy
    from rclpy.context import Context

    from ..ros.executors import PerNodeExecutors

    context = Context()
    rclpy.init(context=context, domain_id=domain_id) if domain_id is not None else rclpy.init(
        context=context
    )
    nodes: list = []
    try:
        nodes.extend(build(context))
        executors = PerNodeExecutors(nodes, context=context)
        thread = threading.Thread(target=executors.spin, daemon=True, name="nav-ros-spin")
        thread.start()
        try:
            yield nodes, thread
        finally:
            executors.shutdown()
            thread.join(timeout=10.0)
    finally:
        for n in nodes:
            n.destroy_node()
        rclpy.try_shutdown(context=context)


def run_ros_episode(
    method_name: str,
    ep: Episode,
    params: NavParams = NavParams(),
    wall_timeout: float = 600.0,
    domain_id: int | None = None,
    world_file: str | None = None,
    overrides: dict[str, dict] | None = None,
    motion: str = "paper",
) -> RosResult:
    """Drive one episode through the real nodes with the ``motion`` robot (module doc); blocks
    until the robot is done."""
    from .sim_robot import SimRobotNode

    m = method_of(method_name)
    if m.name not in ROS_METHODS:
        raise ValueError(
            f"--ros runs {', '.join(ROS_METHODS)} (the chain needs a model), not {method_name!r}"
        )
    if motion not in MOTIONS:
        raise ValueError(f"motion must be one of {', '.join(MOTIONS)}, not {motion!r}")
    if motion == "paper":
        return _run_paper_episode(m, ep, params, wall_timeout, domain_id, world_file, overrides)
    scratch = None
    if world_file is None and len(ep.obstacles):
        # the episode's own low obstacles reach the sim robot as a world file of its room
        scratch = tempfile.TemporaryDirectory(prefix="proxmap_episode_")
        world_file = episode_world_file(ep, params, Path(scratch.name))
    p = with_overrides(node_parameters(m, ep, params, world_file), overrides)
    started = time.monotonic()

    def build(context) -> list:
        robot = SimRobotNode(
            context=context, parameter_overrides=p["sim_robot"], nav_params=params
        )
        return [robot, *chain_nodes(context, p)]

    try:
        with running(domain_id, build) as (nodes, thread):
            robot = nodes[0]
            while (
                not robot.done and time.monotonic() - started < wall_timeout and thread.is_alive()
            ):
                time.sleep(0.05)
        s = dict(robot.status)
    finally:
        if scratch is not None:
            scratch.cleanup()
    wall = time.monotonic() - started
    success = bool(s["success"])
    t = float(s["time"])
    sct = ep.reference_time / max(t, ep.reference_time) if success else 0.0
    return RosResult(
        method_name,
        ep.index,
        success,
        bool(s["collision"]),
        t,
        float(s["distance"]),
        float(sct),
        ep.reference_time,
        wall,
        str(s["state"] if robot.done else "wall_timeout"),
        float(s["min_gap"]),
        int(s["timeouts"]),
    )


def _run_paper_episode(
    m,
    ep: Episode,
    params: NavParams,
    wall_timeout: float,
    domain_id: int | None,
    world_file: str | None,
    overrides: dict[str, dict] | None,
) -> RosResult:
    """``run_ros_episode`` with the paper robot: the offline loop, with a chain of the nodes, in
    the episode's room (or the world of ``world_file``)."""
    from ..nav.episode import run_episode
    from ..nav.low_obstacles import episode_room
    from .paper_robot import ChainTimeout, PaperRobot, governor_inputs_at

    if world_file:
        from ..nav.rooms import room_nav_of
        from ..sim.world_file import read_world_file

        room = room_nav_of(read_world_file(world_file), params)
    else:
        room = episode_room(ep.domain, ep.room, ep.obstacles, params)
    p = with_overrides(node_parameters(m, ep, params, motion="paper"), overrides)
    started = time.monotonic()
    state, result = "success", None

    def build(context) -> list:
        chain = chain_nodes(context, p)
        robot = PaperRobot(
            room,
            "laser" if m.sensor == "laser" else "depth",
            params,
            context=context,
            governor_has=governor_inputs_at(chain[-1]),
            wait_timeout=min(wall_timeout, 30.0),
        )
        return [*chain, robot]

    with running(domain_id, build) as (nodes, _):
        robot = nodes[-1]
        try:
            robot.prime()
            result = run_episode(m.name, ep, params, keep_trajectory=False, room=room, chain=robot)
            if not result.success:
                state = "collision" if result.collision else "failure"
        except ChainTimeout:
            state = "wall_timeout"
    wall = time.monotonic() - started
    if result is None:
        return RosResult(
            m.name,
            ep.index,
            False,
            False,
            0.0,
            0.0,
            0.0,
            ep.reference_time,
            wall,
            state,
            float("nan"),
            1,
        )
    return RosResult(
        m.name,
        ep.index,
        result.success,
        result.collision,
        result.time,
        result.length,
        result.sct,
        ep.reference_time,
        wall,
        state,
        result.min_clearance,
        0,
    )

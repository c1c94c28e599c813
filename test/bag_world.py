"""The bundled simulator bags and their world, for tests that check grids and sensor data against
it.

The world comes from ``bags/<name>_world.json``
(``proxmap_ros.sim.world_file.world_from_description``); distances to footprints are the
simulator's own ``sim.freespace.obstacle_clearance``, evaluated on the proximal grid's cell centres
after the world is expressed in the robot's frame.
"""

from __future__ import annotations

import functools
import json
import math

import numpy as np
from conftest import REPO

from proxmap_ros.core.depth import DepthCameraModel
from proxmap_ros.core.grid import PROXIMAL_GRID, GridGeometry
from proxmap_ros.core.transforms import se2_inverse_apply
from proxmap_ros.sim.freespace import obstacle_clearance
from proxmap_ros.sim.simbags import SimBagSettings, frame_count
from proxmap_ros.sim.world_file import world_from_description
from proxmap_ros.sim.world import World, world_from_primitives

BAGS = REPO / "bags"
NAME = SimBagSettings().name
SCAN_BAG = BAGS / f"{NAME}_scan"
DEPTH_BAG = BAGS / f"{NAME}_depth"
WORLD_FILE = BAGS / f"{NAME}_world.json"
TRUTH_FILE = BAGS / f"{NAME}_truth.npz"

SCAN_TOPICS = {
    "/scan": "sensor_msgs/msg/LaserScan",
    "/odom": "nav_msgs/msg/Odometry",
    "/cmd_vel_nav": "geometry_msgs/msg/Twist",
    "/plan": "nav_msgs/msg/Path",
    "/tf_static": "tf2_msgs/msg/TFMessage",
}
DEPTH_TOPICS = {
    "/depth/image_raw": "sensor_msgs/msg/Image",
    "/depth/camera_info": "sensor_msgs/msg/CameraInfo",
    "/odom": "nav_msgs/msg/Odometry",
    "/cmd_vel_nav": "geometry_msgs/msg/Twist",
    "/plan": "nav_msgs/msg/Path",
    "/tf_static": "tf2_msgs/msg/TFMessage",
}


@functools.cache
def description() -> dict:
    return json.loads(WORLD_FILE.read_text())


@functools.cache
def world() -> World:
    return world_from_description(description())


# --- height bands: which primitives a sensor sees as obstacles, and which it sees over
# ------------


def in_band(lo: float, hi: float):
    """Primitives whose height span [z0, z1] reaches into the band (lo, hi) (lo == hi: a plane,
    such as the laser's); the band convention of ``obstacle_clearance``."""
    return lambda z0, z1: z0 < hi and z1 > lo


def above(hi: float):
    """Primitives wholly above ``hi``: overhangs the sensor does not see as obstacles."""
    return lambda z0, z1: z0 >= hi


def laser_height() -> float:
    return float(description()["sensors"]["laser"]["height"])


DEPTH_DEFAULTS = DepthCameraModel()  # the occupancy_mapper's depth defaults
DEPTH_BAND = (DEPTH_DEFAULTS.floor_tolerance, DEPTH_DEFAULTS.max_obstacle_height)


def selected(w: World, keep) -> World:
    """The primitives of ``w`` for which ``keep(z0, z1)`` holds."""
    boxes = [b for b in w.boxes if keep(b[5], b[6])]
    cylinders = [c for c in w.cylinders if keep(c[3], c[4])]
    return world_from_primitives(boxes, cylinders, w.floor_rects, w.domain, w.room_id)


def in_frame(w: World, pose) -> World:
    """``w`` expressed in the frame of a planar pose (x, y, yaw) given in ``w``'s frame."""
    boxes = w.boxes.copy()
    cylinders = w.cylinders.copy()
    if len(boxes):
        boxes[:, :2] = se2_inverse_apply(pose, boxes[:, :2])
        boxes[:, 2] -= pose[2]
    if len(cylinders):
        cylinders[:, :2] = se2_inverse_apply(pose, cylinders[:, :2])
    return world_from_primitives(boxes, cylinders, domain=w.domain, room_id=w.room_id)


def shrunk(w: World, margin: float) -> World:
    """Every footprint shrunk by ``margin`` on each side (those that vanish are dropped)."""
    boxes = w.boxes.copy()
    boxes[:, 3:5] -= margin
    cylinders = w.cylinders.copy()
    cylinders[:, 2] -= margin
    return world_from_primitives(
        boxes[(boxes[:, 3] > 0) & (boxes[:, 4] > 0)],
        cylinders[cylinders[:, 2] > 0],
        w.floor_rects,
        w.domain,
        w.room_id,
    )


def footprint_distance(
    w: World, pose, geometry: GridGeometry = PROXIMAL_GRID, cap: float = 0.5
) -> np.ndarray:
    """Per grid cell (geometry.shape) of a robot at ``pose``: the distance from the cell centre to
    the
    nearest footprint of ``w``'s primitives (0 inside one, capped at ``cap``), whatever their
    height."""
    xs, ys = geometry.cell_centers()
    return obstacle_clearance(
        in_frame(w, pose), xs, ys, obstacle_height=math.inf, floor_tolerance=-math.inf, cap=cap
    )


def first_door_jamb(pose) -> dict:
    """Frame 0 of the drive: the robot looks along +x with the room's +y wall on its left; a door
    interrupts that wall, and the wall's end beyond the door (the jamb) faces the robot. Returns
    the
    jamb face in base_link: forward distance ``x`` and lateral span ``y0``..``y1``."""
    x0, y0, yaw = pose
    assert abs(yaw) < 1e-6, "the drive starts along +x"
    walls = [
        b
        for b in description()["world"]["boxes"]
        if b["kind"] == "wall"
        and abs(math.sin(b["yaw"])) < 1e-9
        and 0.0 < b["cy"] - abs(b["hy"]) - y0 < 1.5
        and b["cx"] - abs(b["hx"]) > x0
    ]
    assert len(walls) == 1, walls
    (wall,) = walls
    return {
        "x": wall["cx"] - abs(wall["hx"]) - x0,
        "y0": wall["cy"] - abs(wall["hy"]) - y0,
        "y1": wall["cy"] + abs(wall["hy"]) - y0,
        "z1": wall["z1"],
    }


def sensor_frames() -> int:
    """Sensor messages per bag, from the settings the bags were made with (and the drive's
    length)."""
    d = description()
    return frame_count(SimBagSettings(**{**d["settings"], "duration_s": d["path"]["duration_s"]}))

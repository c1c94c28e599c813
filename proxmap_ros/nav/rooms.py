"""The rooms episodes run in: the settings' worlds, and per world what an episode needs of it
(renderer, true free space, the reachable map, the planner's frame, the oracle's raster)."""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ..sim.collect import CollectionParams
from ..sim.freespace import FreeSpaceMap, free_space_map, obstacle_clearance
from ..sim.render import Renderer
from ..sim.world import World, make_cluttered_world, make_world, split_rooms
from . import methods as M
from .params import NavParams
from .planner import CostWeights, MapFrame

#: setting -> (domain, split) of its rooms; "cluttered" is the one larger room of world.py;
#: "living-low" and "living-low-blind" are the living test rooms with low obstacles along each
#: episode's way (``nav.low_obstacles``); "living-train" and "living-val" are for choosing
#: defaults: the model's validation rooms show how it does in rooms it was not fitted to, where
#: the training rooms, on which it nearly matches the Oracle, cannot tell candidates apart
SETTINGS = {
    "living": ("living", "test"),
    "living-low": ("living", "test"),
    "living-low-blind": ("living", "test"),
    "living-train": ("living", "train"),
    "living-val": ("living", "val"),
    "cluttered": ("cluttered", "test"),
    "apartment": ("apartment", "test"),
}

#: Navigation runs in the version-1 living rooms: version 2's denser clutter (more obstacles for
#: the prediction datasets) leaves many rooms without a start and goal that the episode rules
#: accept (0.3 m clear of furniture, 2 m apart, connected).
NAV_WORLD_VERSION = 1


def world_of(domain: str, room: int) -> World:
    if domain == "cluttered":
        return make_cluttered_world(room)
    return make_world(domain, room, version=NAV_WORLD_VERSION)


def setting_rooms(setting: str) -> tuple[str, tuple[int, ...]]:
    if setting not in SETTINGS:
        raise ValueError(f"unknown setting {setting!r} (choose from {', '.join(SETTINGS)})")
    domain, split = SETTINGS[setting]
    if domain == "cluttered":
        return domain, (0,)
    return domain, split_rooms(domain, split)


@dataclass
class RoomNav:
    """Per world: renderer, true free space (robot-sized, for collisions and clearance), the
    reachable map at the planner's inflation (for l_i and episode sampling), oracle raster."""

    world: World
    renderer: Renderer
    truth_free: FreeSpaceMap
    reachable: FreeSpaceMap
    frame: MapFrame
    collect: CollectionParams
    _truth: M.TruthRaster | None = None

    def truth(self) -> M.TruthRaster:
        if self._truth is None:
            self._truth = M.TruthRaster.of(self.world, self.collect)
        return self._truth

    def clearance(self, x, y) -> np.ndarray:
        """Bilinear distance (m, capped) from robot centres to the nearest obstacle footprint."""
        f = self.truth_free
        gx = (np.asarray(x, dtype=np.float64) - f.origin_x) / f.resolution - 0.5
        gy = (np.asarray(y, dtype=np.float64) - f.origin_y) / f.resolution - 0.5
        rows, cols = f.clearance.shape
        c0 = np.clip(np.floor(gx).astype(np.int64), 0, cols - 2)
        r0 = np.clip(np.floor(gy).astype(np.int64), 0, rows - 2)
        tx = np.clip(gx - c0, 0.0, 1.0)
        ty = np.clip(gy - r0, 0.0, 1.0)
        d = f.clearance.astype(np.float64)
        out = (
            (1 - tx) * (1 - ty) * d[r0, c0]
            + tx * (1 - ty) * d[r0, c0 + 1]
            + (1 - tx) * ty * d[r0 + 1, c0]
            + tx * ty * d[r0 + 1, c0 + 1]
        )
        # off the room's floor (a doorway, the hall beyond) the map says nothing: measure the
        # footprints there directly (walls are boxes, so a wall still counts)
        off = (
            ~self.world.inside_floor(x, y)
            | (gx < 0)
            | (gy < 0)
            | (gx > cols - 1)
            | (gy > rows - 1)
        )
        if np.any(off):
            out = np.array(out, dtype=np.float64, copy=True)
            xs, ys = np.broadcast_to(x, out.shape), np.broadcast_to(y, out.shape)
            for k in zip(*np.nonzero(off)) if out.ndim else [()]:
                out[k] = obstacle_clearance(
                    self.world,
                    np.array([[xs[k]]]),
                    np.array([[ys[k]]]),
                    self.collect.max_obstacle_height,
                    self.collect.floor_tolerance,
                    cap=float(d.max()),
                )[0, 0]
        return out


def room_nav(domain: str, room: int, params: NavParams = NavParams()) -> RoomNav:
    return _room_nav(
        domain,
        room,
        params.robot_radius,
        params.weights.inflation,
        params.cell,
        params.map_resolution,
    )


@lru_cache(maxsize=4)
def _room_nav(
    domain: str,
    room: int,
    robot_radius: float,
    inflation: float,
    cell: float,
    map_resolution: float,
) -> RoomNav:
    return room_nav_of(
        world_of(domain, room),
        NavParams(
            cell=cell,
            map_resolution=map_resolution,
            robot_radius=robot_radius,
            weights=CostWeights(inflation=inflation),
        ),
    )


def room_nav_of(world: World, params: NavParams = NavParams()) -> RoomNav:
    """A RoomNav for any world (tests use hand-made ones)."""
    robot_radius, inflation = params.robot_radius, params.weights.inflation
    cell, map_resolution = params.cell, params.map_resolution
    collect = CollectionParams()
    truth_free = free_space_map(
        world, robot_radius, 0.05, collect.max_obstacle_height, collect.floor_tolerance
    )
    reachable = free_space_map(
        world, robot_radius + inflation, 0.05, collect.max_obstacle_height, collect.floor_tolerance
    )
    frame = MapFrame.around(world.bounds, cell, map_resolution)
    return RoomNav(world, Renderer(world), truth_free, reachable, frame, collect)

"""A world as JSON: the obstacle footprints and floor of a ``World``, written beside the
simulator's bags (``<name>_world.json``) and read back by the sim_robot node and the tests."""

from __future__ import annotations

import json
from typing import Any

import numpy as np

from .world import World


def world_description(world: World, world_version: int = 1) -> dict[str, Any]:
    """Obstacle footprints (oriented boxes and circles, in odom) a robot at floor level hits."""
    boxes = [
        {
            "kind": k,
            "cx": b[0],
            "cy": b[1],
            "yaw": b[2],
            "hx": b[3],
            "hy": b[4],
            "z0": b[5],
            "z1": b[6],
        }
        for b, k in zip(world.boxes.tolist(), world.box_kinds)
    ]
    cyls = [
        {"kind": k, "cx": c[0], "cy": c[1], "r": c[2], "z0": c[3], "z1": c[4]}
        for c, k in zip(world.cylinders.tolist(), world.cylinder_kinds)
    ]
    return {
        "kind": "sim_world",
        "frame": "odom",
        "domain": world.domain,
        "room_id": world.room_id,
        "generator_version": world_version,
        "digest": world.digest(),
        "ceiling": world.ceiling,
        "floor_rects": world.floor_rects.tolist(),
        "boxes": boxes,
        "cylinders": cyls,
    }


def read_world_file(path) -> World:
    """The world of a world JSON file (``world_description``'s format). Raises OSError for a
    file that cannot be read, ValueError (json's errors among them) or KeyError for one that is
    not a world."""
    with open(path) as f:
        return world_from_description(json.load(f))


def world_from_description(description: dict[str, Any]) -> World:
    """The ``World`` back from ``world_description`` (or a whole ``<name>_world.json``): the same
    primitives, kinds and floor, so ``digest()`` matches the recorded one. The world's sensor-noise
    flag is not part of the description (False)."""
    w = description.get("world", description)
    boxes = np.array(
        [[b[k] for k in ("cx", "cy", "yaw", "hx", "hy", "z0", "z1")] for b in w["boxes"]],
        dtype=np.float64,
    ).reshape(-1, 7)
    cyls = np.array(
        [[c[k] for k in ("cx", "cy", "r", "z0", "z1")] for c in w["cylinders"]], dtype=np.float64
    ).reshape(-1, 5)
    seed = int(description.get("settings", {}).get("seed", 0))
    return World(
        domain=w["domain"],
        room_id=int(w["room_id"]),
        seed=seed,
        boxes=boxes,
        box_kinds=[b["kind"] for b in w["boxes"]],
        cylinders=cyls,
        cylinder_kinds=[c["kind"] for c in w["cylinders"]],
        floor_rects=np.asarray(w["floor_rects"], dtype=np.float64).reshape(-1, 4),
        ceiling=float(w["ceiling"]),
    )

"""Pictures of datasets and worlds, for people checking that the simulator makes sense."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .. import viz
from ..core import grid as g
from ..data.shards import DatasetError, read_manifest
from .collect import CollectionParams, room_context
from .world import make_world


def preview_pairs(directory, out, pairs: int = 6, seed: int = 0, per_row: int = 2) -> Path:
    """A sheet of (input, target) pictures of random pairs, occupied red / unknown green / free
    blue, forward up."""
    directory = Path(directory)
    manifest = read_manifest(directory)
    shards = manifest["shards"]
    if not shards:
        raise DatasetError(f"{directory} holds no pairs")
    rng = np.random.default_rng(seed)
    picks = []
    # a few random shards, a few random pairs in each: never the whole dataset in memory
    for s in rng.permutation(len(shards))[: max(1, min(len(shards), pairs))]:
        with np.load(directory / shards[int(s)]["file"]) as npz:
            n = len(npz["inputs"])
            for k in rng.choice(
                n, size=min(n, max(1, pairs // max(1, min(len(shards), pairs)) + 1)), replace=False
            ):
                picks.append(
                    (npz["inputs"][k], npz["targets"][k], int(npz["room_id"][k]), npz["pose"][k])
                )
    picks = picks[:pairs]
    rows, labels = [], []
    for start in range(0, len(picks), per_row):
        row = []
        label = []
        for inp, tgt, room, pose in picks[start : start + per_row]:
            row += [viz.counts_rgb(inp), viz.counts_rgb(tgt)]
            label.append(f"room {room}, {math.degrees(pose[2]):.0f}\N{DEGREE SIGN}")
        rows.append(row)
        labels.append(" | ".join(label))
    if manifest.get("sensor") == "wei":
        titles = ["input (lower camera)", "target (lower + higher)"] * per_row
    elif manifest.get("params", {}).get("path_views"):
        titles = ["input (Cam_Center)", "target (3 views + path views)"] * per_row
    else:
        titles = ["input (Cam_Center)", "target (3 views fused)"] * per_row
    near = manifest.get("stats", {}).get("near_field")
    strip = (
        f"; targets know {100 * near['target']['corridor_0.5']:.0f}% of the robot-wide strip "
        "0-0.5 m ahead"
        if near
        else ""
    )
    footer = (
        f"{manifest['domain']}/{manifest['split']}/{manifest.get('sensor', '?')}: "
        f"{manifest['num_pairs']} pairs{strip}; "
        "red occupied, green unknown, blue free; robot at the bottom centre looking up"
    )
    return viz.save_sheet(rows, out, titles=titles, row_labels=labels, footer=footer)


def world_picture(
    domain: str,
    room_id: int,
    out,
    seed: int = 0,
    params: CollectionParams | None = None,
    dpi: int = 90,
    path_xy: np.ndarray | None = None,
) -> Path:
    """Top-down plan: obstacles (dark), things above the robot (light), the free-space map,
    and the data-collection positions."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle, Polygon

    params = params or CollectionParams(seed=seed)
    world = make_world(domain, room_id, seed)
    ctx = room_context(domain, room_id, params, world)
    fm = ctx.free_map
    bx0, by0, bx1, by1 = world.bounds
    fig, ax = plt.subplots(
        figsize=(max(4.0, (bx1 - bx0 + 1.0) * 0.7), max(4.0, (by1 - by0 + 1.0) * 0.7))
    )
    extent = (
        fm.origin_x,
        fm.origin_x + fm.free.shape[1] * fm.resolution,
        fm.origin_y,
        fm.origin_y + fm.free.shape[0] * fm.resolution,
    )
    free_rgb = np.ones(fm.free.shape + (3,))
    free_rgb[fm.free] = np.array(viz.CLASS_COLOURS[g.FREE]) / 255.0 * 0.35 + 0.65
    ax.imshow(free_rgb, origin="lower", extent=extent, interpolation="nearest")
    high = params.max_obstacle_height
    for (cx, cy, yaw, hx, hy, z0, z1), kind in zip(world.boxes, world.box_kinds):
        c, s = math.cos(yaw), math.sin(yaw)
        pts = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]]) @ np.array(
            [[c, s], [-s, c]]
        ) + (cx, cy)
        if kind == "wall":
            colour, alpha = "black", 1.0
        elif z0 >= high:
            colour, alpha = "0.75", 0.6  # above the robot: not an obstacle
        else:
            colour, alpha = viz.CLASS_COLOURS[g.OCCUPIED] / 255.0, 0.55
        ax.add_patch(Polygon(pts, closed=True, facecolor=colour, edgecolor="none", alpha=alpha))
    for cx, cy, r, z0, z1 in world.cylinders:
        colour = "0.75" if z0 >= high else viz.CLASS_COLOURS[g.OCCUPIED] / 255.0
        ax.add_patch(Circle((cx, cy), r, facecolor=colour, edgecolor="none", alpha=0.6))
    if len(ctx.positions):
        ax.plot(ctx.positions[:, 0], ctx.positions[:, 1], ".", color="k", markersize=3)
    if path_xy is not None:
        ax.plot(path_xy[:, 0], path_xy[:, 1], "-", color="orange", linewidth=2)
        ax.plot(path_xy[0, 0], path_xy[0, 1], "o", color="orange")
    ax.set_xlim(bx0 - 0.3, bx1 + 0.3)
    ax.set_ylim(by0 - 0.3, by1 + 0.3)
    ax.set_aspect("equal")
    ax.set_title(
        f"{domain} room {room_id}: {len(ctx.positions)} positions x {len(ctx.yaws)} yaws",
        fontsize=9,
    )
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=dpi)
    plt.close(fig)
    return out

#!/usr/bin/env python3
"""docs/architecture.png: the data flow of proxmap_ros as one picture.

Top: the online chain (sensor -> occupancy_mapper -> predictor -> speed_governor -> base), with
the default topic names on the arrows and the plan, velocity command and odometry inputs. Bottom:
the offline side (simulator, datasets, training and evaluation, bag tools, navigation), which
calls the same pure core as the nodes. Drawn with matplotlib only, so it regenerates anywhere:

    .venv/bin/python scripts/make_architecture.py [--out docs/architecture.png]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.patches import FancyArrowPatch, FancyBboxPatch  # noqa: E402

REPO = Path(__file__).resolve().parent.parent

NODE = "#cfe3f7"  # the package's rclpy nodes
OUTSIDE = "#eeeeee"  # what the robot or nav2 provides
OFFLINE = "#fbe3c4"  # offline tools
CORE = "#d6efd0"  # the pure core
TOPIC = "#1f4e79"


def box(ax, x, y, w, h, title, sub="", colour=NODE, bold=True, size=11):
    """A rounded box with its lower-left corner at (x, y); returns its centre."""
    ax.add_patch(
        FancyBboxPatch(
            (x, y),
            w,
            h,
            boxstyle="round,pad=0.02,rounding_size=0.12",
            facecolor=colour,
            edgecolor="#333333",
            linewidth=1.2,
        )
    )
    if sub:
        ax.text(
            x + w / 2,
            y + h * 0.64,
            title,
            ha="center",
            va="center",
            fontsize=size,
            fontweight="bold" if bold else "normal",
            family="monospace" if bold else None,
        )
        ax.text(
            x + w / 2,
            y + h * 0.28,
            sub,
            ha="center",
            va="center",
            fontsize=8.5,
            color="#333333",
            linespacing=1.15,
        )
    else:
        ax.text(
            x + w / 2,
            y + h / 2,
            title,
            ha="center",
            va="center",
            fontsize=size,
            fontweight="bold" if bold else "normal",
            family="monospace" if bold else None,
        )
    return x + w / 2, y + h / 2


def arrow(
    ax,
    start,
    end,
    label="",
    offset=(0.0, 0.18),
    dashed=False,
    colour="#222222",
    label_colour=TOPIC,
    ha="center",
    rad=0.0,
    size=9.5,
):
    ax.add_patch(
        FancyArrowPatch(
            start,
            end,
            arrowstyle="-|>",
            mutation_scale=16,
            linewidth=1.6,
            color=colour,
            linestyle="--" if dashed else "-",
            connectionstyle=f"arc3,rad={rad}",
            shrinkA=2,
            shrinkB=2,
        )
    )
    if label:
        mx = (start[0] + end[0]) / 2 + offset[0]
        my = (start[1] + end[1]) / 2 + offset[1]
        ax.text(
            mx,
            my,
            label,
            ha=ha,
            va="bottom",
            fontsize=size,
            color=label_colour,
            family="monospace",
            linespacing=1.1,
        )


def draw(out: Path) -> None:
    fig, ax = plt.subplots(figsize=(16, 9.4))
    ax.set_xlim(0, 16)
    ax.set_ylim(0, 9.4)
    ax.axis("off")

    # --- online: the chain ----------------------------------------------------------------
    ax.text(
        0.1,
        9.3,
        "online: rclpy lifecycle nodes (launch, console scripts, or one process "
        "with nodes/composition.py)",
        fontsize=12,
        fontweight="bold",
        va="top",
    )
    ax.text(
        0.1,
        8.85,
        "every node also publishes /diagnostics (1 Hz), offers the lifecycle "
        "services and takes its QoS from qos.* parameters",
        fontsize=9.5,
        color="#444444",
        style="italic",
        va="top",
    )
    y, h = 5.0, 1.3
    box(ax, 0.2, y, 1.8, h, "sensor", "depth camera\nor 2D laser", OUTSIDE, bold=False)
    box(ax, 3.8, y, 2.2, h, "occupancy_mapper", "sensor -> evidence counts\n(log-odds grid)")
    box(ax, 7.4, y, 2.2, h, "predictor", "UNet completes\nthe unknown cells")
    box(ax, 11.0, y, 2.2, h, "speed_governor", "scales cmd_vel by\nfree confidence on plan")
    box(ax, 14.4, y, 1.45, h, "base", "robot base or\ncollision\nmonitor", OUTSIDE, bold=False)
    mid = y + h / 2
    arrow(
        ax,
        (2.0, mid),
        (3.8, mid),
        "scan  or\ndepth/image_raw\n+ depth/camera_info",
        offset=(0.0, 0.1),
        size=9,
    )
    arrow(ax, (6.0, mid), (7.4, mid), "proxmap/\nobserved")
    arrow(ax, (9.6, mid), (11.0, mid), "proxmap/\nfree_confidence")
    arrow(ax, (13.2, mid), (14.4, mid), "cmd_vel")

    # inputs of the governor: planner / controller and odometry
    box(
        ax,
        9.9,
        7.2,
        2.6,
        0.95,
        "planner + controller",
        "(nav2 or your own)",
        OUTSIDE,
        bold=False,
        size=10,
    )
    box(ax, 13.1, 7.2, 1.9, 0.95, "odometry", "odom -> base_link", OUTSIDE, bold=False, size=10)
    arrow(ax, (10.9, 7.2), (11.5, y + h), "plan", offset=(-0.5, -0.05))
    arrow(ax, (11.9, 7.2), (12.2, y + h), "cmd_vel_in", offset=(0.2, -0.05), ha="left")
    arrow(ax, (13.8, 7.2), (12.9, y + h), "odom", offset=(0.35, 0.0), ha="left")
    # sensor mount from /tf_static
    box(
        ax,
        4.0,
        7.2,
        1.8,
        0.95,
        "robot description",
        "static transforms",
        OUTSIDE,
        bold=False,
        size=10,
    )
    arrow(ax, (4.9, 7.2), (4.9, y + h), "/tf_static", offset=(0.12, -0.05), ha="left")
    # side outputs
    arrow(ax, (7.9, y), (7.9, 4.1), "", colour="#555555")
    ax.text(
        7.9,
        3.95,
        "proxmap/predicted\n(RViz, cost maps)",
        ha="center",
        va="top",
        fontsize=9,
        color=TOPIC,
        family="monospace",
    )
    arrow(ax, (12.1, y), (12.1, 4.1), "", colour="#555555")
    ax.text(
        12.1,
        3.95,
        "proxmap/speed_scale",
        ha="center",
        va="top",
        fontsize=9,
        color=TOPIC,
        family="monospace",
    )

    # --- offline: tools on the same core ------------------------------------------------------
    ax.plot([0.1, 15.9], [3.3, 3.3], color="#999999", linewidth=1, linestyle=":")
    ax.text(
        0.1,
        3.2,
        "offline: the learning side and the bag tools",
        fontsize=12,
        fontweight="bold",
        va="top",
    )
    oy, oh = 1.45, 1.15
    box(
        ax,
        0.2,
        oy,
        2.8,
        oh,
        "bag/",
        "replay, demo, bag-eval,\nbag-dataset -> pairs",
        OFFLINE,
        size=10,
    )
    box(
        ax, 3.8, oy, 2.2, oh, "sim/", "procedural rooms,\nray-cast depth + laser", OFFLINE, size=10
    )
    box(
        ax,
        6.6,
        oy,
        2.2,
        oh,
        "data/shards",
        "three-view datasets\n(proxmap dataset)",
        OFFLINE,
        size=10,
    )
    box(
        ax,
        9.4,
        oy,
        2.6,
        oh,
        "learning/",
        "train, calibrate, evaluate\n(Tables I/II)",
        OFFLINE,
        size=10,
    )
    box(ax, 12.8, oy, 3.05, oh, "nav/", "closed-loop episodes,\nSCT (Table III)", OFFLINE, size=10)
    omid = oy + oh / 2
    arrow(ax, (6.0, omid), (6.6, omid))
    arrow(ax, (8.8, omid), (9.4, omid))
    # models feed the predictor; bags feed the chain
    arrow(
        ax,
        (10.5, oy + oh),
        (9.2, y),
        "models/*.pt",
        offset=(0.2, -0.3),
        dashed=True,
        colour="#8a5a00",
        label_colour="#8a5a00",
        ha="left",
    )
    arrow(
        ax,
        (1.1, oy + oh),
        (1.1, y),
        "bag replay\n(proxmap demo,\n proxmap replay)",
        offset=(0.15, -0.45),
        dashed=True,
        colour="#8a5a00",
        label_colour="#8a5a00",
        ha="left",
        size=9,
    )

    # the core everything shares
    box(
        ax,
        0.2,
        0.15,
        15.65,
        0.85,
        "proxmap_ros/core/  (pure numpy, no rclpy)",
        "grid.py encoding  -  laser.py / depth.py / raycast.py sensor -> counts  -  "
        "completion.py free confidence  -  speed_law.py / governor.py   "
        "(the nodes call the same functions)",
        CORE,
        size=10,
    )
    for x in (1.6, 4.9, 7.7, 10.7, 14.3):
        ax.plot([x, x], [1.0, oy], color="#4a7f3f", linewidth=1.2)

    fig.tight_layout(pad=0.3)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=REPO / "docs" / "architecture.png")
    args = ap.parse_args(argv)
    draw(args.out)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

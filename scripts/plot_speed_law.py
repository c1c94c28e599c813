#!/usr/bin/env python3
"""docs/speed_law.png: the speed law's scale vs. corridor confidence and vs. obstacle distance.

Every point is ``core.speed_law.evaluate`` on a constructed grid and a straight plan, so the
picture is the law as shipped, not a re-drawing of its formulas.

    .venv/bin/python scripts/plot_speed_law.py [--out docs/speed_law.png]
"""

from __future__ import annotations

import argparse
import dataclasses
import platform
import sys
from pathlib import Path

import numpy as np

from proxmap_ros.core import speed_law as law
from proxmap_ros.core.grid import (
    COUNT_MIN,
    FREE,
    OCCUPIED,
    PROXIMAL_GRID as G,
    UNKNOWN,
    encode_counts,
)
from proxmap_ros.viz import CLASS_COLOURS

REPO = Path(__file__).resolve().parent.parent
PATH = np.stack([np.linspace(0.0, 4.0, 81), np.zeros(81)], axis=1)


def colour(cls: int):
    return tuple(CLASS_COLOURS[cls] / 255.0)


def scale_vs_confidence(params: law.SpeedLawParams, values: np.ndarray) -> np.ndarray:
    return np.array(
        [law.evaluate(np.full(G.shape, v, np.int8), G, PATH, params).target for v in values]
    )


def scale_vs_distance(
    params: law.SpeedLawParams, cell_value: int, distances: np.ndarray
) -> np.ndarray:
    """A 10 cm band of cells of ``cell_value`` across the corridor at each distance, the rest
    free."""
    out = []
    x, _ = G.cell_centers()
    for d in distances:
        wire = np.full(G.shape, 100, np.int8)
        wire[(x >= d) & (x < d + 0.1)] = cell_value
        out.append(law.evaluate(wire, G, PATH, params).target)
    return np.array(out)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", type=Path, default=REPO / "docs" / "speed_law.png")
    args = parser.parse_args(argv)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    p = law.SpeedLawParams()
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10.5, 4.2))

    values = np.arange(0, 101)
    ax1.plot(
        values / 100,
        scale_vs_confidence(p, values),
        color=colour(FREE),
        lw=2,
        label=f"defaults (min_scale {p.min_scale}, full speed from {p.full_speed_confidence})",
    )
    alt = dataclasses.replace(p, min_scale=0.0, full_speed_confidence=1.0)
    ax1.plot(
        values / 100,
        scale_vs_confidence(alt, values),
        color="0.4",
        lw=1.2,
        ls="--",
        label="min_scale 0, full speed at 1.0 (pure proportion)",
    )
    ax1.axvspan(
        0,
        p.occupied_confidence,
        color=colour(OCCUPIED),
        alpha=0.12,
        label=f"occupied class (P(free) <= {p.occupied_confidence:.3f}): stop",
    )
    ax1.axhline(
        p.min_scale, color=colour(UNKNOWN), lw=1, ls=":", label="unknown corridor -> min_scale"
    )
    sensed = (100 - encode_counts(np.arange(-1, COUNT_MIN - 1, -1))) / 100.0
    ax1.plot(
        sensed,
        np.full(sensed.shape, 0.04),
        "|",
        color=colour(FREE),
        ms=8,
        label="P(free) of sensed cells, counts -1 .. -10",
    )
    ax1.set_xlabel("free confidence P(free) of every corridor cell")
    ax1.set_ylabel("speed scale")
    ax1.set_ylim(-0.03, 1.05)
    ax1.set_title("scale vs. confidence (uniform corridor)", fontsize=10)
    ax1.legend(fontsize=7, loc="upper left")

    distances = np.arange(0.0, 2.4, 0.02)
    for value, cls, label in (
        (0, OCCUPIED, "occupied band (P(free) 0)"),
        (-1, UNKNOWN, "unknown band (-1)"),
        (55, FREE, "doubtful band (P(free) 0.55)"),
    ):
        ax2.plot(
            distances, scale_vs_distance(p, value, distances), color=colour(cls), lw=2, label=label
        )
    for d, name in (
        (p.stop_distance, "stop_dist"),
        (p.slowdown_distance, "slowdown_dist"),
        (p.lookahead, "lookahead_dist"),
    ):
        ax2.axvline(d, color="0.5", lw=0.8, ls="--")
        ax2.text(d, 1.02, name, fontsize=7, ha="center", va="bottom")
    ax2.set_xlabel("distance to a 10 cm band across the corridor [m], rest free")
    ax2.set_ylabel("speed scale")
    ax2.set_ylim(-0.03, 1.12)
    ax2.set_title("scale vs. distance of a doubtful or occupied band", fontsize=10)
    ax2.legend(fontsize=7, loc="lower right")

    script = Path(sys.argv[0]).resolve()
    script = script.relative_to(REPO) if script.is_relative_to(REPO) else script.name
    command = " ".join(
        [".venv/bin/python", str(script)] + (argv if argv is not None else sys.argv[1:])
    )
    footer = (
        f"core.speed_law.evaluate on the {G.size}x{G.size} grid, straight plan, robot_width "
        f"{p.robot_width} m, "
        f"aggregation {p.aggregation}; made by `{command}` on {platform.node() or 'host'} "
        f"({platform.machine()}, Python {platform.python_version()})"
    )
    fig.text(0.5, 0.01, footer, ha="center", va="bottom", fontsize=7)
    fig.tight_layout(rect=(0, 0.04, 1, 1))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=110)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

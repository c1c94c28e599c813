#!/usr/bin/env python3
"""docs/speed_trace.png: the speed governor's scale over the bundled drive, one line per demo run.

Reads the ``/proxmap/speed_scale`` stream that ``proxmap demo`` recorded into ``OUT/grids``. The
governor answers every ``cmd_vel_in`` of the bag (20 Hz), so message k is at k / 20 s of the
drive, whatever the replay's pacing was.

    .venv/bin/python scripts/plot_speed_trace.py out/figures_depth out/figures_scan [--out
    docs/speed_trace.png]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from proxmap_ros.bag.codec import deserialize
from proxmap_ros.bag.io import BagError, BagReader

REPO = Path(__file__).resolve().parent.parent
COMMAND_RATE_HZ = 20.0  # cmd_vel_nav in the bundled bags (sim.simbags odom_rate_hz)


def scales(run: Path) -> np.ndarray:
    with BagReader(run / "grids") as bag:
        topics = [t for t in bag.topics if t.endswith("/proxmap/speed_scale")]
        if not topics:
            raise BagError(
                f"{run / 'grids'} has no /proxmap/speed_scale (was the governor skipped?)"
            )
        return np.array(
            [deserialize(m.data, m.msgtype).data for m in bag.messages(topics)], dtype=np.float64
        )


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path, help="proxmap demo output folders")
    parser.add_argument("--out", type=Path, default=REPO / "docs" / "speed_trace.png")
    args = parser.parse_args(argv)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 3.2), dpi=100)
    for run in args.runs:
        try:
            s = scales(run)
            summary = json.loads((run / "summary.json").read_text())
        except (OSError, BagError, ValueError) as err:
            print(f"plot_speed_trace: {run}: {err}", file=sys.stderr)
            return 1
        t = np.arange(len(s)) / COMMAND_RATE_HZ
        ax.plot(t, s, label=f"{summary['input']} (mean {s.mean():.2f})")
    ax.set_xlabel("drive time [s] (one governor output per 20 Hz command)")
    ax.set_ylabel("speed scale")
    ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right")
    ax.set_title("speed_governor on the bundled drive (proxmap demo --rate 1)", fontsize=10)
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

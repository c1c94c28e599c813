"""Where the speed goes: what limits the speed law on each move, per method (training rooms).

For every move of every episode it records the law's target and, among the corridor cells within
slowdown_dist, those still unknown after the memory recall (split into the depth camera's blind
strip, x < 0.5 m in base_link, and beyond) and those known but below full-speed confidence.
Calls the same ``core.speed_law`` functions the runner does (wrapped, not copied).

    nice -n 10 .venv/bin/python scripts/nav_diagnose.py --episodes 18 --methods baseline proxmap
    three-cameras oracle

``--episode K`` (with ``--setting``/``--seed``) prints one episode's moves instead: the law's
target per move and its reason, per method, to see where one method loses time to another.
"""

from __future__ import annotations

import argparse

import numpy as np

from proxmap_ros.core import speed_law
from proxmap_ros.nav import episode as E


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=18)
    parser.add_argument("--setting", default="living-train")
    parser.add_argument("--seed", type=int, default=0, help="episode family (default 0)")
    parser.add_argument("--episode", type=int, help="print this one episode's moves")
    parser.add_argument(
        "--methods", nargs="+", default=["baseline", "proxmap", "three-cameras", "oracle"]
    )
    args = parser.parse_args()
    import torch

    torch.set_num_threads(1)
    evaluate = speed_law.evaluate
    rows: list[tuple] = []

    def recording(wire, geometry, path, params, recall=None):
        d = evaluate(wire, geometry, path, params, recall=recall)
        cor = speed_law.corridor_cells(path, geometry, params)
        c = speed_law.corridor_confidence(wire, cor)
        x, y = geometry.cell_center(cor.i, cor.j)
        unknown = np.isnan(c)
        if recall is not None and unknown.any():
            c[unknown] = recall(x[unknown], y[unknown])
        footprint = np.hypot(x, y) <= params.robot_width / 2 + geometry.resolution / np.sqrt(2)
        near = (cor.s <= params.slowdown_distance) & ~footprint
        still = np.isnan(c) & near
        low = (
            ~np.isnan(c)
            & (c < params.full_speed_confidence - 0.015)
            & (c > params.occupied_confidence)
            & near
        )
        rows.append((d.target, still.sum(), (still & (x < 0.5)).sum(), low.sum(), d.reason))
        return d

    E.speed_law.evaluate = recording
    if args.episode is not None:
        episode = E.make_episodes(args.setting, args.episode + 1, args.seed)[args.episode]
        for m in args.methods:
            rows.clear()
            r = E.run_episode(m, episode)
            moves = " ".join(f"{target:.2f}{reason[0].lower()}" for target, *_, reason in rows)
            print(f"{m}: SCT {r.sct:.3f}, {r.time:.1f} s; target per move, reason: {moves}")
        return 0
    episodes = E.make_episodes(args.setting, args.episodes, args.seed)
    print(
        "| method | moves | mean target | moves with unknown near cells | ... all in the blind "
        "strip | "
        "moves with doubtful known near cells | SCT |\n| --- | ---: | ---: | ---: | ---: | ---: | "
        "---: |"
    )
    for m in args.methods:
        rows.clear()
        results = [E.run_episode(m, e) for e in episodes]
        a = np.array([row[:4] for row in rows], dtype=np.float64)
        unknown, blind, low = a[:, 1] > 0, (a[:, 1] > 0) & (a[:, 1] == a[:, 2]), a[:, 3] > 0
        print(
            f"| {m} | {len(a)} | {a[:, 0].mean():.2f} | {unknown.mean():.0%} | {blind.mean():.0%} "
            f"| {low.mean():.0%} | "
            f"{np.mean([r.sct for r in results]):.3f} |",
            flush=True,
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

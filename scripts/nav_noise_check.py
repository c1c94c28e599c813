"""Is it the sensor noise? One method on chosen episodes, with the setting's sensor noise and
without it (only the apartment's sensors are noisy; ``CollectionParams.noise``). For a run that
loses its path it also says where, and how many planner cells the robot's cost map blocks there
that the truth's leaves free (``nav.episode.path_to`` wrapped, not copied).

Written for the apartment's episodes that fail for every method, the Oracle included
(docs/navigation.md, "What is not done"): an episode that still fails without noise fails for
another reason, in what the camera's map or the planner make of the room.

    python scripts/nav_noise_check.py --setting apartment --episodes 12 42 48 66 78
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np  # noqa: E402

from proxmap_ros.nav import episode as E  # noqa: E402
from proxmap_ros.nav.low_obstacles import episode_room  # noqa: E402
from proxmap_ros.nav.params import NavParams  # noqa: E402
from proxmap_ros.nav.planner import truth_cost_map  # noqa: E402
from proxmap_ros.nav.rooms import SETTINGS  # noqa: E402

_plan = E.path_to


def first_lost(runner):
    """Run ``runner()`` with the planner watched: (its result, the cost map and pose of the
    first step that found no path, or None)."""
    lost: list = []

    def watched(cost_map, pose, goal_cell):
        path = _plan(cost_map, pose, goal_cell)
        if path is None and not lost:
            lost.append((cost_map, tuple(pose)))
        return path

    E.path_to = watched
    try:
        return runner(), (lost[0] if lost else None)
    finally:
        E.path_to = _plan


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--setting", default="apartment", choices=sorted(SETTINGS))
    parser.add_argument("--seed", type=int, default=0, help="episode family (default 0)")
    parser.add_argument("--method", default="oracle")
    parser.add_argument("--episodes", type=int, nargs="+", required=True, metavar="K")
    args = parser.parse_args(argv)
    if min(args.episodes) < 0:
        print("nav_noise_check: error: episode indices must be >= 0", file=sys.stderr)
        return 2
    params = NavParams()
    episodes = E.make_episodes(args.setting, max(args.episodes) + 1, seed=args.seed, params=params)
    print(
        "episode | noise: success, steps without a path, SCT [first step without a path: pose, "
        "cells blocked that the truth leaves free] | no noise: the same"
    )
    for k in args.episodes:
        ep = episodes[k]
        room = episode_room(ep.domain, ep.room, ep.obstacles, params)
        quiet = dataclasses.replace(room, collect=dataclasses.replace(room.collect, noise="off"))
        truth_blocked = np.isinf(truth_cost_map(room.frame, room.reachable.is_free).cost)
        cells = []
        for variant in (room, quiet):
            try:
                r, lost = first_lost(
                    lambda: E.run_episode(
                        args.method, ep, params, keep_trajectory=False, room=variant
                    )
                )
            except (KeyError, ValueError) as err:
                print(f"nav_noise_check: error: {err}", file=sys.stderr)
                return 2
            cell = f"{'yes' if r.success else 'no'}, {r.no_path}, {r.sct:.3f}"
            if lost is not None:
                cost_map, (x, y, _) = lost
                extra = int(np.sum(np.isinf(cost_map.cost) & ~truth_blocked))
                cell += f" [at ({x:.2f}, {y:.2f}), {extra}]"
            cells.append(cell)
        print(f"{k} | " + " | ".join(cells))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

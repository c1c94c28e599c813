"""Is it the sensor noise? One method on chosen episodes, with the setting's sensor noise and
without it (only the apartment's sensors are noisy; ``CollectionParams.noise``).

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

from proxmap_ros.nav.episode import make_episodes, run_episode  # noqa: E402
from proxmap_ros.nav.low_obstacles import episode_room  # noqa: E402
from proxmap_ros.nav.params import NavParams  # noqa: E402
from proxmap_ros.nav.rooms import SETTINGS  # noqa: E402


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
    episodes = make_episodes(args.setting, max(args.episodes) + 1, seed=args.seed, params=params)
    print("episode | noise: success, steps without a path, SCT | no noise: the same")
    for k in args.episodes:
        ep = episodes[k]
        room = episode_room(ep.domain, ep.room, ep.obstacles, params)
        quiet = dataclasses.replace(room, collect=dataclasses.replace(room.collect, noise="off"))
        cells = []
        for variant in (room, quiet):
            try:
                r = run_episode(args.method, ep, params, keep_trajectory=False, room=variant)
            except (KeyError, ValueError) as err:
                print(f"nav_noise_check: error: {err}", file=sys.stderr)
                return 2
            cells.append(f"{'yes' if r.success else 'no'}, {r.no_path}, {r.sct:.3f}")
        print(f"{k} | " + " | ".join(cells))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

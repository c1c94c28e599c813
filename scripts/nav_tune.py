"""Choose navigation defaults on the TRAINING rooms (living train split, never the test rooms).

Runs ``proxmap navigate``'s experiment for each configuration below on the same training-room
episodes and writes one table (SCT of Baseline and ProxMaP, the gain, speed, collisions) to
``--out``/tuning.md and tuning.json. Each configuration changes one thing from the base, so the
table reads as one-at-a-time sensitivities.

    nice -n 10 .venv/bin/python scripts/nav_tune.py --episodes 36 --out runs/nav_tune
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

from proxmap_ros.nav.episode import NavParams, with_params
from proxmap_ros.nav.experiment import machine, run_experiment

CONFIGS = {
    "base: memory_time 10 s, sensed_memory_confidence 0.9, lead's mapping 90/89, full speed "
    "0.9, weights 1/1.25/1.5": {"weights.unknown": 1.5},
    "sensed_memory_confidence 0 (the governor today)": {"law.sensed_memory_confidence": 0.0},
    "memory_time 3 s (the governor today)": {"memory_time": 3.0},
    "memory_time 20 s": {"memory_time": 20.0},
    "full_speed_confidence 0.8": {"law.full_speed_confidence": 0.8},
    "predicted_free_max 75": {"mapping.predicted_free_max": 75},
    "sensed_free_min 75, predicted_free_max 74, full speed 0.75": {
        "mapping.sensed_free_min": 75,
        "mapping.predicted_free_max": 74,
        "law.full_speed_confidence": 0.75,
        "law.sensed_memory_confidence": 0.75,
    },
    "percentile 10 aggregation": {"law.aggregation": "percentile", "law.percentile": 10.0},
    "weights: unknown 2.0": {"weights.unknown": 2.0},
    "weights: unknown 1.25 (= predicted free)": {"weights.unknown": 1.25},
    "weights: predicted free 1.0 (= sensed free)": {"weights.predicted_free": 1.0},
    "weights: predicted occupied blocked": {"weights.predicted_occupied": math.inf},
    "weights: unknown 3.0": {"weights.unknown": 3.0},
    "weights: unknown 2.0, predicted free 1.5": {
        "weights.unknown": 2.0,
        "weights.predicted_free": 1.5,
    },
}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=36)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--methods", nargs="+", default=["baseline", "proxmap"])
    parser.add_argument(
        "--only", nargs="*", default=None, help="run only these configuration names"
    )
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    rows = []
    json_path = args.out / "tuning.json"
    done = json.loads(json_path.read_text()) if json_path.exists() else {}
    for name, changes in CONFIGS.items():
        if args.only and name not in args.only:
            continue
        if (
            name in done
            and done[name]["n"] == args.episodes
            and done[name]["methods"] == args.methods
        ):
            rows.append((name, done[name]))
            continue
        params = with_params(NavParams(), **{"weights.unknown": 1.5, **changes})
        started = time.perf_counter()
        doc = run_experiment(
            args.methods,
            "living-train",
            args.episodes,
            args.out / "runs" / str(len(done)),
            params=params,
            workers=args.workers,
            progress=False,
            figures=0,
        )
        entry = {
            "n": args.episodes,
            "methods": args.methods,
            "changes": {k: str(v) for k, v in changes.items()},
            "table": doc["table"],
            "wall_s": time.perf_counter() - started,
        }
        done[name] = entry
        json_path.write_text(json.dumps(done, indent=1, default=float))
        rows.append((name, entry))
        print(name, {m: round(r["sct"], 3) for m, r in doc["table"].items()}, flush=True)
    lines = [
        f"Navigation defaults chosen on the living TRAINING rooms ({args.episodes} episodes, seed "
        "0), "
        f"on {machine()}; `scripts/nav_tune.py --episodes {args.episodes}`.",
        "",
        "| configuration | "
        + " | ".join(f"SCT {m}" for m in args.methods)
        + " | ProxMaP gain [95% CI] | mean speed (m/s) "
        + " / ".join(args.methods)
        + " | collisions |",
        "| --- | " + " | ".join("---:" for _ in args.methods) + " | ---: | ---: | ---: |",
    ]
    for name, e in rows:
        t = e["table"]
        p = t.get("proxmap", {})
        gain = (
            f"{100 * p['gain']:+.1f}% [{100 * p['gain_lo']:+.1f}, {100 * p['gain_hi']:+.1f}]"
            if "gain" in p
            else "-"
        )
        lines.append(
            f"| {name} | "
            + " | ".join(f"{t[m]['sct']:.3f}" for m in args.methods if m in t)
            + f" | {gain} | "
            + " / ".join(f"{t[m]['mean_speed']:.3f}" for m in args.methods if m in t)
            + f" | {sum(t[m]['collisions'] for m in t)} |"
        )
    (args.out / "tuning.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

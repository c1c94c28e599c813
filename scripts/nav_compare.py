"""Paired comparisons between navigation runs of the same episodes (setting, seed, count).

Each ``RUN:METHOD[=LABEL]`` names one method of one ``proxmap navigate`` output folder; runs made
with different settings (``--set``) or model folders (``--models``) drive the same episodes, so
their SCT pair episode by episode. Prints each entry's SCT, its gain over the first entry, its
gain over the second (for "ProxMaP above the nearest fill": the issue's target) with the paired
bootstrap 95% interval, and the share of the first-to-last gap it closes.

    python scripts/nav_compare.py runs/nav/living:baseline runs/nav/living:nearest \
        runs/nav/living:proxmap runs/nav/living:oracle [--markdown]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from proxmap_ros.nav.experiment import paired_gain  # noqa: E402


def load(entry: str) -> tuple[str, dict, np.ndarray, int]:
    """(label, run document, per-episode SCT, collisions) of ``RUN:METHOD[=LABEL]``."""
    spec, _, label = entry.partition("=")
    run, _, method = spec.rpartition(":")
    path = Path(run) / "results.json"
    if not run or not path.is_file():
        raise SystemExit(f"nav_compare: {spec!r} is not RUN:METHOD with RUN/results.json")
    doc = json.loads(path.read_text())
    rows = sorted((r for r in doc["results"] if r["method"] == method), key=lambda r: r["episode"])
    if not rows:
        raise SystemExit(f"nav_compare: {run} has no method {method!r} ({doc['methods']})")
    sct = np.array([r["sct"] for r in rows])
    return label or f"{Path(run).name}:{method}", doc, sct, sum(r["collision"] for r in rows)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("entries", nargs="+", help="RUN:METHOD[=LABEL]; the first is the reference")
    ap.add_argument("--markdown", action="store_true", help="a markdown table")
    args = ap.parse_args()
    loaded = [load(e) for e in args.entries]
    first = loaded[0][1]
    for label, doc, sct, _ in loaded[1:]:
        if (doc["setting"], doc["seed"], doc["n"]) != (
            first["setting"],
            first["seed"],
            first["n"],
        ):
            raise SystemExit(f"nav_compare: {label} drove other episodes than {loaded[0][0]}")
    base, second, last = loaded[0][2], loaded[min(1, len(loaded) - 1)][2], loaded[-1][2]
    head = (
        f"| run | SCT | gain over {loaded[0][0]} | gain over {loaded[min(1, len(loaded) - 1)][0]} "
        "| share of the gap to the last | collisions |"
    )
    print(head if args.markdown else head.replace("|", " "))
    if args.markdown:
        print("| --- | ---: | ---: | ---: | ---: | ---: |")
    gap = last.mean() - base.mean()
    for label, _, sct, collisions in loaded:
        g, lo, hi = paired_gain(sct, base)
        g2, lo2, hi2 = paired_gain(sct, second)
        share = (sct.mean() - base.mean()) / gap if gap else float("nan")
        cells = [
            label,
            f"{sct.mean():.3f}",
            f"{100 * g:+.1f}% [{100 * lo:+.1f}, {100 * hi:+.1f}]",
            f"{100 * g2:+.1f}% [{100 * lo2:+.1f}, {100 * hi2:+.1f}]",
            f"{100 * share:.0f}%",
            str(collisions),
        ]
        print("| " + " | ".join(cells) + " |" if args.markdown else "  ".join(cells))
    print(
        f"\n{first['setting']}, seed {first['seed']}, {first['n']} episodes; paired bootstrap 95% "
        "intervals (2000 resamples)"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

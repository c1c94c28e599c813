"""Per-building table of ``proxmap evaluate`` outputs: the shipped and the mix-trained laser model
against the nearest-known fill, evaluation cells and the paper's all-cells protocol, with the
issue's targets (occupied F1 at least 12 points over the nearest-known fill, better free F1, at
most 10% left unknown) checked per row.

    python scripts/mix_report.py runs/score [--out table.md]

``runs/score/<model>/<building>_<fov>/results.json``, as ``scripts/mix_train.sh score`` and the
shipped model's runs write them; <fov> is 90 or 0 (every beam).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

NEAREST = "Nearest known cell"
MARGIN = 0.12  # occupied F1 over the nearest-known fill
MAX_LEFT_UNKNOWN = 0.10


def _pct(x: float) -> str:
    return f"{100 * x:.1f}"


def rows(root: Path) -> list[str]:
    out = [
        "| building | input | pairs | model | eval. free F1 | eval. occupied F1 | left unknown "
        "| nearest free / occupied F1 | paper free / unknown / occupied F1 | targets |",
        "| --- | --- | ---: | --- | ---: | ---: | ---: | ---: | ---: | --- |",
    ]
    for results in sorted(root.glob("*/*/results.json")):
        model_dir, case = results.parent.parent.name, results.parent.name
        building, _, fov = case.rpartition("_")
        r = json.loads(results.read_text())
        methods = r["methods"]
        near = methods.get(NEAREST)
        for name, m in methods.items():
            if "model" not in m:
                continue
            row, paper = m["row"], m["paper"]
            targets = "-"
            if near is not None:
                nr = near["row"]
                ok = [
                    row["occupied"]["f1"] >= nr["occupied"]["f1"] + MARGIN,
                    row["free"]["f1"] > nr["free"]["f1"],
                    row["left_unknown"] <= MAX_LEFT_UNKNOWN,
                ]
                targets = (
                    "met"
                    if all(ok)
                    else "missed: "
                    + ", ".join(
                        what
                        for what, good in zip(("occupied +12", "free", "unknown"), ok)
                        if not good
                    )
                )
            nearest = (
                f"{_pct(near['row']['free']['f1'])} / {_pct(near['row']['occupied']['f1'])}"
                if near is not None
                else "-"
            )
            out.append(
                f"| {building} | {'every beam' if fov == '0' else fov + ' deg'} "
                f"| {r['dataset']['pairs']} | {Path(m['model']).name} ({model_dir}) "
                f"| {_pct(row['free']['f1'])} | {_pct(row['occupied']['f1'])} "
                f"| {_pct(row['left_unknown'])} | {nearest} "
                f"| {_pct(paper['free']['f1'])} / {_pct(paper['unknown']['f1'])} / "
                f"{_pct(paper['occupied']['f1'])} | {targets} |"
            )
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("root", type=Path)
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args(argv)
    if not args.root.is_dir():
        print(f"error: {args.root} is not a directory", file=sys.stderr)
        return 2
    text = "\n".join(rows(args.root)) + "\n"
    if args.out:
        args.out.write_text(text)
    print(text, end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())

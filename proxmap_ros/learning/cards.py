"""Model cards and the results page, written from the files themselves (checkpoint configs and
``proxmap evaluate`` JSON), so a number in the docs is always a number some command produced.

    python -m proxmap_ros.learning.cards card MODEL.pt --eval A/results.json B/results.json \
        --command "proxmap train ..." --out models/MODEL.md
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from .checkpoint import read_checkpoint
from .metrics import markdown_table, pct

# The paper's Table I (AI2THOR living rooms) and Table II (HM3D), in its column order:
# F1 free/unknown/occupied, precision f/u/o, recall f/u/o, accuracy. Percent.
PAPER_TABLE_I = {
    "Reg-UNet (MSE)": (82.09, 90.39, 67.08, 73.91, 96.31, 60.28, 92.32, 85.15, 75.62, 90.94),
    "Reg-UNet (BCE)": (81.37, 89.53, 65.08, 72.03, 96.76, 57.49, 93.51, 83.30, 74.99, 90.85),
    "Reg-GAN": (77.90, 91.14, 67.51, 81.78, 89.57, 69.19, 74.38, 92.77, 65.91, 86.92),
    "Class-GAN": (82.86, 93.08, 72.22, 82.58, 92.32, 81.14, 83.14, 93.85, 65.07, 89.71),
    "ProxMaP": (85.43, 94.19, 76.12, 87.42, 92.38, 88.07, 83.52, 96.07, 67.02, 92.44),
}
PAPER_TABLE_II = {
    "Reg-UNet (MSE)": (79.99, 85.91, 56.33, 72.24, 93.52, 44.48, 89.59, 79.45, 76.79, 90.08),
    "Reg-UNet (BCE)": (78.70, 84.40, 49.92, 69.70, 94.84, 36.96, 90.37, 76.02, 76.91, 90.81),
    "Reg-GAN": (75.05, 88.25, 56.21, 82.38, 85.42, 51.17, 68.92, 91.28, 62.36, 83.55),
    "Class-GAN": (80.27, 90.04, 70.81, 81.65, 89.04, 76.01, 78.93, 91.05, 66.28, 86.41),
    "ProxMaP": (81.50, 90.91, 74.11, 84.32, 89.07, 84.22, 78.86, 92.83, 66.16, 87.54),
}


def paper_table(table: dict[str, tuple[float, ...]]) -> str:
    cols = ("F1 free", "F1 unknown", "F1 occupied", "P free", "P unknown", "P occupied",
            "R free", "R unknown", "R occupied", "Accuracy")
    lines = ["| Method (paper's numbers) | " + " | ".join(cols) + " |", "| --- |" + " ---: |" * len(cols)]
    for name, vals in table.items():
        lines.append(f"| {name} | " + " | ".join(f"{v:.2f}%" for v in vals) + " |")
    return "\n".join(lines)


def eval_table(results_json, rename: dict[str, str] | None = None) -> str:
    result = json.loads(Path(results_json).read_text())
    rows = {(rename or {}).get(m, m): v["row"] for m, v in result["methods"].items()}
    return markdown_table(rows)


def training_summary(config: dict[str, Any]) -> list[str]:
    t = config.get("training", {})
    net = config.get("network", {})
    data = t.get("data", {})
    lines = [
        f"- variant: `{config.get('variant')}` ({config.get('title')}), task {config.get('task')}",
        f"- network: UNet, 5 encoder + 5 decoder blocks, base width {net.get('width')}, "
        + ("2x2-pooled input (UNet at 128 x 128, mapped back to 256 x 256)" if net.get("pool") == 2
           else "full resolution"),
        f"- training data: `{data.get('path')}` ({data.get('pairs')} pairs), validation "
        f"`{t.get('val', {}).get('path')}` ({t.get('val', {}).get('pairs')} pairs)",
        f"- budget: {t.get('epochs_trained')} epochs, {t.get('seconds', 0) / 60:.1f} min wall time on "
        f"{t.get('device')} ({t.get('threads')} threads, {t.get('machine')}), batch {t.get('batch')}, "
        f"Adam lr {t.get('lr')}, seed {t.get('seed')}, mirror augmentation {t.get('augment')}",
        f"- best epoch (lowest validation loss): {t.get('best_epoch')}, validation loss "
        f"{t.get('best_val_loss', float('nan')):.4f}",
    ]
    figs = t.get("best_val_figures") or {}
    if figs:
        lines.append(f"- validation at the best epoch: occupied F1 {pct(figs.get('val_occupied_f1'))}, "
                     f"occupied precision {pct(figs.get('val_occupied_precision'))}, free F1 "
                     f"{pct(figs.get('val_free_f1'))}, accuracy {pct(figs.get('val_accuracy'))} "
                     f"(evaluation cells)")
    return lines


def model_card(model_path, evals: list[Path], commands: list[str], notes: list[str] | None = None) -> str:
    model_path = Path(model_path)
    config = read_checkpoint(model_path)["config"]
    parts = [f"# Model card: `{model_path.name}`", ""]
    parts += training_summary(config)
    size_mb = model_path.stat().st_size / 1e6
    parts += [f"- file: {size_mb:.1f} MB, state_dict + JSON config (`proxmap_ros.learning.checkpoint`)", ""]
    parts += ["## Scores", ""]
    for ev in evals:
        if not Path(ev).is_file():
            parts += [f"Not scored on the set of `{ev}` (no evaluation output).", ""]
            continue
        result = json.loads(Path(ev).read_text())
        mine = {m: v for m, v in result["methods"].items()
                if "model" not in v or Path(v["model"]).name == model_path.name}
        parts += [f"On `{result['dataset']['path']}` ({result['dataset']['pairs']} pairs), with the "
                  f"non-learned rows for comparison:", "",
                  markdown_table({m: v["row"] for m, v in mine.items()}), ""]
    parts += ["Free / occupied figures and accuracy are on the evaluation cells (unknown in the input, "
              "known in the target); unknown figures on the inpainting cells (unknown in the input); see "
              "`proxmap_ros/learning/metrics.py` and docs/results.md.", "", "## Reproduce", "", "```"]
    parts += commands
    parts += ["```", ""]
    if notes:
        parts += ["## Notes", ""] + [f"- {n}" for n in notes] + [""]
    return "\n".join(parts)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m proxmap_ros.learning.cards")
    sub = parser.add_subparsers(dest="what", required=True)
    card = sub.add_parser("card", help="write a model card")
    card.add_argument("model", type=Path)
    card.add_argument("--eval", nargs="*", type=Path, default=[])
    card.add_argument("--command", action="append", default=[])
    card.add_argument("--note", action="append", default=[])
    card.add_argument("--out", type=Path, required=True)
    args = parser.parse_args(argv)
    if args.what == "card":
        args.out.write_text(model_card(args.model, args.eval, args.command, args.note))
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

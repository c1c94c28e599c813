"""Model cards, written from the files themselves (checkpoint configs and ``proxmap evaluate``
JSON), so a number in the docs is always a number some command produced; and the command line
of the docs pages (``results_page`` writes docs/results.md).

    python -m proxmap_ros.learning.cards card MODEL.pt --eval A/results.json B/results.json \
        --command "proxmap train ..." --out models/MODEL.md
    python -m proxmap_ros.learning.cards results --out docs/results.md
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

from .checkpoint import read_checkpoint
from .metrics import markdown_distance_table, markdown_paper_table, markdown_table, pct
from .near_field import markdown_near_field
from .results_page import class_mix, loss_sweep, results_page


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
        + (
            "2x2-pooled input (UNet at 128 x 128, mapped back to 256 x 256)"
            if net.get("pool") == 2
            else "full resolution"
        ),
        f"- training data: `{data.get('path')}` ({data.get('pairs')} pairs), validation "
        f"`{t.get('val', {}).get('path')}` ({t.get('val', {}).get('pairs')} pairs)",
        *mix_lines(t),
        f"- budget: {t.get('epochs_trained')} epochs, {t.get('seconds', 0) / 60:.1f} min wall "
        "time on "
        f"{t.get('device')} ({t.get('threads')} threads, {t.get('machine')}), batch "
        f"{t.get('batch')}, "
        f"Adam lr {t.get('lr')}, seed {t.get('seed')}, mirror augmentation {t.get('augment')}",
        f"- best epoch (lowest validation loss): {t.get('best_epoch')}, validation loss "
        f"{t.get('best_val_loss', float('nan')):.4f}",
    ]
    loss = t.get("loss") or {}
    if loss:
        w = loss.get("class_weights") or [1, 1, 1]
        freq = loss.get("class_frequencies")
        lines.append(
            "- loss: "
            + (
                "focal (gamma " + format(loss.get("focal_gamma"), "g") + ")"
                if loss.get("focal_gamma")
                else "cross-entropy"
            )
            + f", class weights free/unknown/occupied {w[0]:.3g} / {w[1]:.3g} / {w[2]:.3g}"
            + (
                f" ((1 / frequency)^{loss.get('class_weight_power'):g}, training-set class mix "
                f"{' / '.join(pct(f) for f in freq)})"
                if freq
                else " (plain)"
            )
            + (
                f", input-unknown cells x{loss.get('inpaint_weight'):g}"
                if loss.get("inpaint_weight", 1) != 1
                else ""
            )
        )
    figs = t.get("best_val_figures") or {}
    if figs:
        lines.append(
            f"- validation at the best epoch: occupied F1 {pct(figs.get('val_occupied_f1'))}, "
            f"occupied precision {pct(figs.get('val_occupied_precision'))}, free F1 "
            f"{pct(figs.get('val_free_f1'))}, accuracy {pct(figs.get('val_accuracy'))} "
            f"(evaluation cells, argmax)"
        )
    d = config.get("decision")
    if d:
        v = d.get("validation") or {}
        if d.get("rule") == "thresholds":
            rule = (
                f"occupied if P(occ) >= {d['occupied_min_p']:.2f}, else free if P(free) >= "
                f"{d['free_min_p']:.2f}, else unknown"
            )
        else:
            rule = "argmax" if d.get("rule") == "argmax" else str(d.get("chosen"))
        lines.append(
            "- decision rule (in the file, used by GridPredictor, the predictor node and "
            "`proxmap "
            f"evaluate`): {rule}; chosen on `{d.get('chosen_on')}` ({d.get('val_pairs')} pairs) "
            "by "
            f"{d.get('objective')}"
        )
        if v:
            a = d.get("argmax") or {}
            lines.append(
                f"- validation with the rule: free F1 {pct(v.get('free_f1'))}, occupied F1 "
                f"{pct(v.get('occupied_f1'))}, unknown F1 {pct(v.get('unknown_f1'))}, left "
                "unknown "
                f"{pct(v.get('left_unknown'))} (argmax: {pct(a.get('free_f1'))}, "
                f"{pct(a.get('occupied_f1'))}, "
                f"{pct(a.get('unknown_f1'))}, {pct(a.get('left_unknown'))})"
            )
    return lines


def mix_lines(training: dict[str, Any]) -> list[str]:
    """The card's account of a mix (``proxmap train --mix``): each training source with its
    sampling share, and every real drive that went in, by content hash and split, so a reader
    can tell which buildings the model has seen and which it was validated on."""
    lines = []
    for key, what in (("data", "training"), ("val", "validation")):
        sources = (training.get(key) or {}).get("sources") or []
        for s in sources:
            share = f", {100 * s['share']:.0f}% of the draws" if key == "data" else ""
            fov = s.get("input_fov")
            width = "every beam" if fov is None else f"{round(math.degrees(fov))} deg"
            detail = (
                f"real drives, input field of view {width}"
                if s.get("kind") == "bags"
                else f"simulator ({s.get('domain')} {s.get('sensor')}, laser drawn per pair: "
                f"{bool(s.get('laser_randomize'))}, path views {s.get('path_views')})"
            )
            lines.append(
                f"- {what} source `{s.get('path')}`: {s.get('pairs')} pairs{share}; {detail}; "
                f"generator version {s.get('version')}"
            )
            for b in s.get("bags") or []:
                if b.get("pairs") == 0:
                    continue
                how = "split by time" if b.get("assignment") == "time" else "whole"
                lines.append(
                    f"  - `{b.get('path')}` sha256 `{b.get('sha256')}` ({how}"
                    + (f", {b['pairs']} pairs" if b.get("pairs") is not None else "")
                    + ")"
                )
    mix = training.get("mix")
    if mix:
        lines.append(f"- mix: {mix.get('how')}")
    return lines


def model_card(
    model_path,
    evals: list[Path],
    commands: list[str],
    notes: list[str] | None = None,
    figures: list[tuple[str, str]] | None = None,
) -> str:
    model_path = Path(model_path)
    config = read_checkpoint(model_path)["config"]
    parts = [f"# Model card: `{model_path.name}`", ""]
    parts += training_summary(config)
    size_mb = model_path.stat().st_size / 1e6
    parts += [
        f"- file: {size_mb:.1f} MB, state_dict + JSON config (`proxmap_ros.learning.checkpoint`)",
        "",
    ]
    parts += ["## Scores", ""]
    for ev in evals:
        if not Path(ev).is_file():
            parts += [f"Not scored on the set of `{ev}` (no evaluation output).", ""]
            continue
        result = json.loads(Path(ev).read_text())
        mine = {
            m: v
            for m, v in result["methods"].items()
            if "model" not in v or Path(v["model"]).name == model_path.name
        }
        parts += [f"### `{result['dataset']['path']}` ({result['dataset']['pairs']} pairs)", ""]
        if all("paper" in v for v in mine.values()):
            parts += [
                "(a) The paper's protocol (all cells, per-map normalised confusion averaged over "
                "maps):",
                "",
                markdown_paper_table({m: v["paper"] for m, v in mine.items()}),
                "",
            ]
        parts += [
            "(b) Evaluation cells, with the non-learned fills:",
            "",
            markdown_table({m: v["row"] for m, v in mine.items()}),
            "",
        ]
        if all("occupied_by_distance" in v for v in mine.values()):
            parts += [
                "Occupied F1 by distance from the robot (evaluation cells):",
                "",
                markdown_distance_table({m: v["occupied_by_distance"] for m, v in mine.items()}),
                "",
            ]
        near = {m: v["near_field"] for m, v in mine.items() if v.get("near_field")}
        if near:
            parts += ["(c) The near field ahead of the robot (the navigation figures):", ""]
            parts += [markdown_near_field(near), ""]
    parts += [
        "(b): free / occupied figures and accuracy are on the evaluation cells (unknown in the "
        "input, "
        "known in the target); unknown figures on the inpainting cells (unknown in the input); "
        "see "
        "`proxmap_ros/learning/metrics.py` and docs/results.md.",
        "",
    ]
    for caption, png in figures or []:
        parts += [f"![{caption}]({png})", "", f"*{caption}*", ""]
    parts += ["## Reproduce", "", "```"]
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
    card.add_argument(
        "--figure",
        nargs=2,
        action="append",
        default=[],
        metavar=("CAPTION", "PNG"),
        help="a figure to show (path relative to the card)",
    )
    card.add_argument("--out", type=Path, required=True)
    res = sub.add_parser(
        "results", help="write docs/results.md from models/eval and the model files"
    )
    res.add_argument("--eval-dir", type=Path, default=Path("models/eval"))
    res.add_argument("--models-dir", type=Path, default=Path("models"))
    res.add_argument("--machine", default="a 2-core x86-64 CPU shared with other jobs, no GPU")
    res.add_argument("--out", type=Path, default=Path("docs/results.md"))
    res.add_argument("--note", action="append", default=[])
    sw = sub.add_parser(
        "sweep", help="summarise calibrated loss-sweep checkpoints (validation only) as JSON"
    )
    sw.add_argument("models", nargs="+", type=Path)
    sw.add_argument("--out", type=Path, required=True)
    mix = sub.add_parser("classmix", help="write the target class mix of datasets as JSON")
    mix.add_argument("directories", nargs="+", type=Path)
    mix.add_argument("--out", type=Path, required=True)
    args = parser.parse_args(argv)
    if args.what == "results":
        args.out.write_text(results_page(args.eval_dir, args.models_dir, args.machine, args.note))
        print(f"wrote {args.out}")
        return 0
    if args.what == "sweep":
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(loss_sweep(args.models), indent=1) + "\n")
        print(f"wrote {args.out}")
        return 0
    if args.what == "classmix":
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(class_mix(args.directories), indent=1) + "\n")
        print(f"wrote {args.out}")
        return 0
    if args.what == "card":
        args.out.write_text(
            model_card(args.model, args.eval, args.command, args.note, args.figure)
        )
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

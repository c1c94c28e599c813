"""Write docs/real_bags.md from the outputs of scripts/intel_finetune.sh (nothing is typed in by
hand).

    python scripts/real_bags_page.py RUN_DIR --out docs/real_bags.md

RUN_DIR holds ds/summary.json (bag-dataset), run/ (the fine-tune: best.pt, log.csv),
eval/results.json (proxmap evaluate on ds/test), bag_eval/report.json (proxmap bag-eval) and
times.json (wall seconds of each step, written by the script).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from proxmap_ros.learning import metrics as M  # noqa: E402
from proxmap_ros.learning.checkpoint import read_checkpoint  # noqa: E402

TARGET_LEFT_UNKNOWN = 0.15
TARGET_PAPER_UNKNOWN_F1 = 0.70
TARGET_SCANS = 6000
TARGET_MINUTES = 20.0


def fov_name(fov) -> str:
    """The laser input of a bag-dataset summary's ``input_fov`` (rad; None = every beam)."""
    return "every-beam" if fov is None else f"{math.degrees(fov):.0f}-degree"


def pct(x) -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{100 * x:.1f}%"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("run", type=Path)
    ap.add_argument("--out", type=Path, default=Path("docs/real_bags.md"))
    ap.add_argument("--machine", default="")
    args = ap.parse_args(argv)
    run = args.run
    ds = json.loads((run / "ds" / "summary.json").read_text())
    ev = json.loads((run / "eval" / "results.json").read_text())
    be = json.loads((run / "bag_eval" / "report.json").read_text())
    times = json.loads((run / "times.json").read_text())
    tuned_cfg = read_checkpoint(run / "proxmap_laser_intel.pt")["config"]
    tr = tuned_cfg["training"]
    bag = ds["bags"][0]
    methods = ev["methods"]
    names = list(methods)
    shipped = next(
        n
        for n in names
        if methods[n].get("model", "").endswith(times["shipped_model"].split("/")[-1])
    )
    tuned = next(
        n for n in names if methods[n].get("model", "").endswith("proxmap_laser_intel.pt")
    )
    near = "Nearest known cell"
    row = {n: methods[n]["row"] for n in names}
    paper = {n: methods[n]["paper"] for n in names}

    def f1(n, c):
        return row[n][c]["f1"]

    def pf1(n, c):
        return paper[n][c]["f1"]

    checks = [
        (
            "fine-tuned occupied F1 > shipped",
            f1(tuned, "occupied") > f1(shipped, "occupied"),
            f"{pct(f1(tuned, 'occupied'))} vs {pct(f1(shipped, 'occupied'))}",
        ),
        (
            "fine-tuned occupied F1 > nearest known",
            f1(tuned, "occupied") > f1(near, "occupied"),
            f"{pct(f1(tuned, 'occupied'))} vs {pct(f1(near, 'occupied'))}",
        ),
        (
            "fine-tuned free F1 > shipped",
            f1(tuned, "free") > f1(shipped, "free"),
            f"{pct(f1(tuned, 'free'))} vs {pct(f1(shipped, 'free'))}",
        ),
        (
            "fine-tuned free F1 > nearest known",
            f1(tuned, "free") > f1(near, "free"),
            f"{pct(f1(tuned, 'free'))} vs {pct(f1(near, 'free'))}",
        ),
        (
            f"fine-tuned left unknown <= {pct(TARGET_LEFT_UNKNOWN)}",
            row[tuned]["left_unknown"] <= TARGET_LEFT_UNKNOWN,
            pct(row[tuned]["left_unknown"]),
        ),
        *[
            (
                f"fine-tuned {c} F1 > shipped, paper's all-cells protocol",
                pf1(tuned, c) > pf1(shipped, c),
                f"{pct(pf1(tuned, c))} vs {pct(pf1(shipped, c))}",
            )
            for c in ("occupied", "free")
        ],
        (
            f"fine-tuned unknown F1 >= {pct(TARGET_PAPER_UNKNOWN_F1)}, paper's protocol",
            pf1(tuned, "unknown") >= TARGET_PAPER_UNKNOWN_F1,
            pct(pf1(tuned, "unknown")),
        ),
    ]
    scans = bag["scans"]
    ds_s, train_s = times["bag_dataset_s"], times["train_s"]
    # bag-dataset grows with scans x views fused (the Intel drive has ~3 views a frame, a 10 Hz
    # drive up to max_views = 12); the fine-tune is bounded by its time budget, calibration by the
    # val pairs
    views = bag["truth"]["views_per_frame"].get("mean", 1.0)
    max_views = ds["motion_truth"]["max_views"]
    ds_scaled = ds_s * TARGET_SCANS / scans * (1 + max_views) / (1 + views)
    budget_s = 60.0 * times["time_budget_min"]
    calib_s = max(train_s - tr.get("seconds", train_s), 0.0)
    val_scaled = calib_s * TARGET_SCANS / scans
    total_scaled = ds_scaled + min(train_s - calib_s, budget_s + 120) + val_scaled
    dense = times.get("dense")
    if dense:  # measured on the 6000-scan stand-in (scripts/dense_timing_bag.py)
        total = (dense["bag_dataset_s"] + dense["train_s"]) / 60
        checks.append(
            (
                f"bag-dataset + train for {dense['scans']} scans <= {TARGET_MINUTES:g} min "
                "(measured on the "
                "stand-in)",
                total <= TARGET_MINUTES,
                f"{total:.1f} min (bag-dataset {dense['bag_dataset_s'] / 60:.1f}, "
                f"train {dense['train_s'] / 60:.1f})",
            )
        )
    else:
        checks.append(
            (
                f"bag-dataset + train for {TARGET_SCANS} scans <= {TARGET_MINUTES:g} min (scaled)",
                total_scaled / 60 <= TARGET_MINUTES,
                f"{total_scaled / 60:.1f} min",
            )
        )
    checks.append(
        (
            "bag-eval on the Intel bag <= 3 min",
            be["seconds"]["total"] <= 180,
            f"{be['seconds']['total']:.0f} s",
        )
    )

    dec = tuned_cfg.get("decision", {})
    lines = [
        "# ProxMaP on a real robot's bag: the Intel Research Lab drive",
        "",
        "Written by `bash scripts/intel_finetune.sh` (which ran every command below and then "
        "`python scripts/real_bags_page.py`); rerun it to refresh every number here.",
        "",
        f"Machine: {args.machine or times.get('machine')} (shared with other jobs: every time "
        "here is wall "
        "time on a loaded box).",
        "",
        f"Bag: `{bag['path']}` (sha256 `{bag['sha256'][:16]}...`), {scans} scans on "
        f"{bag['topic']} "
        f"(180 degrees, one every ~0.7 m of driving); mount {bag['mount']}; poses from "
        f"{bag['poses']}. "
        f"Shipped model: `{times['shipped_model']}` (sha256 `{times['shipped_sha256'][:16]}...`). "
        f"Laser input: {fov_name(ds.get('input_fov')).replace('-', ' ')} in bag-dataset, "
        + (
            "(not recorded)"
            if "laser_fov_deg" not in be
            else "every beam"
            if not be["laser_fov_deg"]
            else f"{be['laser_fov_deg']:g} degrees"
        )
        + " in bag-eval (`--fov`; the default is the chain's, `proxmap_ros/inputs.py`).",
        "",
        "## Targets",
        "",
        "| target | met | measured |",
        "| --- | --- | --- |",
        *[f"| {name} | {'yes' if ok else '**no**'} | {value} |" for name, ok, value in checks],
        "",
        "## Commands",
        "",
        "```",
        *times["commands"],
        "```",
        "",
        "## Data: motion ground truth and the split",
        "",
        f"The truth knows {pct(bag['truth']['truth_known_fraction'].get('mean'))} of each grid on "
        "average, the "
        f"{fov_name(ds.get('input_fov'))} input "
        f"{pct(bag['truth'].get('input_known_fraction', {}).get('mean'))}; "
        f"{bag['truth']['views_per_frame'].get('mean', 0):.1f} views fused per frame. Pairs: "
        "train "
        f"{bag['pairs']['train']}, validation {bag['pairs']['val']}, test {bag['pairs']['test']} "
        f"({bag['pairs']['excluded']} test frames within {ds['split_rule']['exclusion_m']:g} m of "
        "a training or "
        "validation pose dropped). The first 70% of the drive trains (its last 15% validates), "
        "the last 30% "
        "tests.",
        "",
        "## Fine-tuning",
        "",
        f"From the shipped laser model, lr {tr.get('lr')}, batch {tr.get('batch')}, "
        f"{tr.get('epochs_trained')} epochs "
        f"(the last one cut by the budget where it ran out; best {tr.get('best_epoch')}) in "
        f"{tr.get('seconds', 0) / 60:.1f} min of training, "
        f"{tr.get('threads')} torch threads. Loss: {json.dumps(tr.get('loss'))}: "
        + _unknown_loss(tr.get("loss") or {})
        + " Decision rule chosen on "
        f"the validation split ({dec.get('val_pairs')} pairs, objective: {dec.get('objective')}): "
        f"{dec.get('chosen')}"
        + (
            f", occupied if P(occ) >= {dec.get('occupied_min_p')}, free if P(free) >= "
            f"{dec.get('free_min_p')}"
            if dec.get("chosen") == "thresholds"
            else ""
        )
        + ".",
        "",
        f"Wall time on this machine: bag-dataset {ds_s:.0f} s, train (with the validation-split "
        "calibration) "
        f"{train_s / 60:.1f} min; the fine-tune stops when its "
        f"{times['time_budget_min']:g}-minute budget runs out "
        "(`--strict-budget`: mid-epoch if need be). "
        + (
            f"A {dense['scans']}-scan drive (10 Hz, 10 minutes) was timed on a stand-in "
            "(`scripts/dense_timing_bag.py`: "
            "the Intel scans repeated along the interpolated odometry, ~0.1 m apart; for timing "
            "only, its scores "
            f"mean nothing): bag-dataset {dense['bag_dataset_s'] / 60:.1f} min, train "
            f"{dense['train_s'] / 60:.1f} min"
            + (f" (measured {dense['measured']})." if dense.get("measured") else ".")
            if dense
            else f"Scaled to a {TARGET_SCANS}-scan drive: bag-dataset {ds_scaled / 60:.1f} min "
            "(scans x (1 + views), "
            f"{max_views} views a frame at most), the fine-tune its budget, calibration "
            f"{val_scaled / 60:.1f} min: "
            f"about {total_scaled / 60:.1f} min in all."
        ),
        "",
        f"## Test part ({ev['dataset']['pairs']} pairs): `proxmap evaluate --data ds/test`",
        "",
        "(a) The paper's protocol: all cells, per-map normalised confusion averaged over maps.",
        "",
        M.markdown_paper_table({n: methods[n]["paper"] for n in names}),
        "",
        "(b) Evaluation cells (unknown in the input, known in the motion truth); left unknown = "
        "share of them "
        "a method did not fill.",
        "",
        M.markdown_table(row),
        "",
        "Occupied F1 by distance from the robot (evaluation cells):",
        "",
        M.markdown_distance_table({n: methods[n]["occupied_by_distance"] for n in names}),
        "",
        "Reading the tables. The evaluation cells of this drive are "
        f"{pct(row['Unknown -> free']['accuracy'])} free, so free F1 says little there (filling "
        "every unknown cell with free scores highest) and occupied F1 is the figure that tells "
        "the methods apart. The evaluation cells cannot see a model that fills what nobody "
        "could know; the paper's all-cells protocol does (its unknown F1): "
        + "; ".join(
            f"{n}: free / unknown / occupied F1 {pct(pf1(n, 'free'))} / "
            f"{pct(pf1(n, 'unknown'))} / {pct(pf1(n, 'occupied'))}"
            for n in names
            if methods[n].get("model")
        )
        + ".",
        "",
        "## The chain on the bag: `proxmap bag-eval` (frames after 70% of the drive: "
        f"{be['frames_scored']})",
        "",
        "Scored as the predictor publishes (sensed cells kept); these frames include the revisits "
        "the test "
        "split drops, so they differ from the table above.",
        "",
        "| Method | F1 free (eval.) | F1 occupied (eval.) | left unknown | F1 free (paper) | F1 "
        "unknown (paper) | F1 occupied (paper) |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for n, s in be["scores"].items():
        e, a = s["evaluation_cells"], s["paper"]
        label = n if s.get("role", "baseline") == "baseline" else f"{n} ({s['role']})"
        lines.append(
            f"| {label} | {pct(e['free']['f1'])} | {pct(e['occupied']['f1'])} | "
            f"{pct(e['left_unknown'])} | "
            f"{pct(a['free']['f1'])} | {pct(a['unknown']['f1'])} | {pct(a['occupied']['f1'])} |"
        )
    c = be["chain"]
    lat = (c.get("latency_from_sensor") or {}).get("/proxmap/predicted") or {}
    lines += [
        "",
        f"Latency sensor -> predicted p50 {lat.get('p50_ms')} ms, p95 {lat.get('p95_ms')} ms; "
        "skipped by "
        f"the predictor {c.get('skipped_by_predictor')}; unanswered frames "
        f"{c.get('unanswered_frames')}; "
        f"speed scale {c.get('speed_scale') or 'none (the bag has no plan or velocity command)'}. "
        f"bag-eval took {be['seconds']['total']:.0f} s (the chain on the scored part "
        f"{be['seconds']['chain']:.0f} s, in a process of its own beside the motion truth "
        f"{be['seconds']['truth']:.0f} s and the scoring)"
        + (
            f"; load average {times['load_before_bag_eval']} (1, 5, 15 min) as it started."
            if times.get("load_before_bag_eval")
            else "."
        ),
        "",
    ]
    write_below_marker(args.out, "\n".join(lines) + "\n")
    print(f"wrote {args.out}")
    for name, ok, value in checks:
        print(f"  {'met   ' if ok else 'MISSED'} {name}: {value}")
    return 0


#: The comment that ends the hand-written part of docs/real_bags.md; what follows it is ours.
MARKER = "<!-- Everything below is the output of scripts/real_bags_page.py"


def write_below_marker(out: Path, generated: str) -> None:
    """Replace what follows the marker comment (the workflow above it stays); a file without the
    marker is written whole."""
    text = out.read_text() if out.exists() else ""
    start = text.find(MARKER)
    end = text.find("-->", start) if start >= 0 else -1
    if end < 0:
        out.write_text(generated)
        return
    out.write_text(text[: end + len("-->")] + "\n\n" + generated)


def _unknown_loss(loss: dict) -> str:
    """What the fine-tune's loss does with the cells the motion truth does not know."""
    w = loss.get("unknown_target_weight", 1.0)
    if loss.get("seen_unknown_weight") is not None:
        return (
            f"cells no view could see are unknown with weight {w:g} "
            f"(`--unknown-target-weight`), those a view saw and the truth left undecided are "
            f"left out (weight {loss['seen_unknown_weight']:g}; `bag.visibility`)."
        )
    if w == 0:
        return "cells the motion truth does not know are left out (`--unknown-target-weight 0`)."
    return f"cells the motion truth does not know weigh {w:g}."


if __name__ == "__main__":
    sys.exit(main())

"""docs/results.md, written from the evaluation JSON in ``models/eval/`` and the checkpoint
configs in ``models/``: every table of both protocols, the fills beside every model, the paper's
own rows beside protocol (a), the class mix, the loss sweep, the training budgets and the latency
run. ``python -m proxmap_ros.learning.cards results`` writes it.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from ..inputs import profile
from .checkpoint import read_checkpoint
from .metrics import markdown_distance_table, markdown_paper_table, markdown_table, pct

# The paper's Table I (AI2THOR living rooms) and Table II (HM3D), in its column order:
# F1 free/unknown/occupied, precision f/u/o, recall f/u/o, accuracy. Percent.
PAPER_TABLE_I: dict[str, tuple[float, ...]] = {
    "Reg-UNet (MSE)": (82.09, 90.39, 67.08, 73.91, 96.31, 60.28, 92.32, 85.15, 75.62, 90.94),
    "Reg-UNet (BCE)": (81.37, 89.53, 65.08, 72.03, 96.76, 57.49, 93.51, 83.30, 74.99, 90.85),
    "Reg-GAN": (77.90, 91.14, 67.51, 81.78, 89.57, 69.19, 74.38, 92.77, 65.91, 86.92),
    "Class-GAN": (82.86, 93.08, 72.22, 82.58, 92.32, 81.14, 83.14, 93.85, 65.07, 89.71),
    "ProxMaP": (85.43, 94.19, 76.12, 87.42, 92.38, 88.07, 83.52, 96.07, 67.02, 92.44),
}
PAPER_TABLE_II: dict[str, tuple[float, ...]] = {
    "Reg-UNet (MSE)": (79.99, 85.91, 56.33, 72.24, 93.52, 44.48, 89.59, 79.45, 76.79, 90.08),
    "Reg-UNet (BCE)": (78.70, 84.40, 49.92, 69.70, 94.84, 36.96, 90.37, 76.02, 76.91, 90.81),
    "Reg-GAN": (75.05, 88.25, 56.21, 82.38, 85.42, 51.17, 68.92, 91.28, 62.36, 83.55),
    "Class-GAN": (80.27, 90.04, 70.81, 81.65, 89.04, 76.01, 78.93, 91.05, 66.28, 86.41),
    "ProxMaP": (81.50, 90.91, 74.11, 84.32, 89.07, 84.22, 78.86, 92.83, 66.16, 87.54),
}


def class_mix(directories) -> dict[str, Any]:
    """Target class mix of datasets: occupied share of all cells, of known cells, and of the
    evaluation cells (unknown in the input, known in the target)."""

    from ..data.shards import load_dataset, read_manifest

    out = {}
    for d in map(Path, directories):
        data = load_dataset(d)
        t, i = data["targets"], data["inputs"]
        occ = int((t > 0).sum())
        free = int((t < 0).sum())
        ev = (i == 0) & (t != 0)
        m = read_manifest(d)
        out[d.name] = {
            "path": str(d),
            "pairs": int(len(t)),
            "generator_version": m.get("generator_version"),
            "occupied_all": occ / t.size,
            "occupied_known": occ / max(occ + free, 1),
            "known_all": (occ + free) / t.size,
            "occupied_evaluation": float(((t > 0) & ev).sum() / max(int(ev.sum()), 1)),
            "dropped": m.get("stats", {}).get("too_occupied"),
            "poses": m.get("stats", {}).get("poses"),
        }
    return out


def loss_sweep(models) -> list[dict[str, Any]]:
    """Per sweep checkpoint: its loss, budget and validation figures (argmax and its calibrated
    rule)."""
    rows = []
    for m in map(Path, models):
        c = read_checkpoint(m)["config"]
        t = c.get("training", {})
        d = c.get("decision") or {}
        rows.append(
            {
                "model": str(m),
                "name": c.get("name"),
                "loss": t.get("loss"),
                "pairs": t.get("data", {}).get("pairs"),
                "epochs": t.get("epochs_trained"),
                "minutes": round(t.get("seconds", 0) / 60, 1),
                "threads": t.get("threads"),
                "val": d.get("chosen_on"),
                "val_pairs": d.get("val_pairs"),
                "argmax": d.get("argmax"),
                "rule": {k: d.get(k) for k in ("rule", "occupied_min_p", "free_min_p")},
                "with_rule": d.get("validation"),
            }
        )
    return rows


def _load(path) -> Any:
    """The JSON in ``path`` (an object or a list), or None when there is no such file."""
    p = Path(path)
    return json.loads(p.read_text()) if p.is_file() else None


def _f(x) -> float:
    return float("nan") if x is None else float(x)


def results_page(
    eval_dir: Path, models_dir: Path, machine: str, notes: list[str] | None = None
) -> str:
    """docs/results.md: every table from ``models/eval/*/results.json`` (both protocols, the
    fills beside every model, the paper's rows beside protocol (a)), the class mix, the training
    budgets from the checkpoints, the latency run, and the targets the models are held to."""
    E = Path(eval_dir)
    parts = [
        "# Results: ProxMaP, its variants and the non-learned fills on the simulator's datasets",
        "",
        "Written by `python -m proxmap_ros.learning.cards results` from the evaluation outputs in "
        "`models/eval/` and the model files' configs; `bash models/reproduce.sh` reruns every "
        "command. "
        f"Machine: {machine}. The paper trained 64-wide UNets to early stopping on a "
        "GPU; every model here is a short CPU run whose budget is in the table at the end.",
        "",
        "## How the cells are scored: two protocols",
        "",
        "- **(a) the paper's protocol**, as the official ProxMaP code scores "
        "(test_classification.py): for "
        "each map, the 3 x 3 confusion matrix over all 256 x 256 cells normalised by the cell "
        "count "
        "(sklearn's `normalize='all'`), averaged over the maps; precision / recall / F1 and "
        "accuracy "
        "from the averaged matrix (`metrics.paper_protocol`). Observed cells count too, so the "
        "input "
        "alone already scores well here: this protocol compares with the paper's Table I / II.",
        "- **(b) evaluation cells** (`metrics.evaluation_cell_protocol`): free / occupied P / R / "
        "F1 and "
        "accuracy on the cells unknown in the input and known in the target (what prediction "
        "adds); "
        "the unknown class on the inpainting cells (unknown in the input); **left unknown** = "
        "share of "
        "the evaluation cells a method did not fill. Also occupied F1 by distance from the robot.",
        "",
        "Non-learned rows in every table: **No prediction** (the input), **Unknown -> free** (the "
        "optimistic planner), **Nearest known cell** (each unknown cell takes the class of the "
        "nearest "
        "observed cell). Learned models are read by the **decision rule stored in their file** "
        "(`core.completion.DecisionRule`, `config['decision']`): thresholds chosen on the "
        "validation "
        "rooms by `proxmap_ros.learning.calibration` for ProxMaP; the argmax for the old "
        "classification "
        "variants (no rule stored), the paper's 0.495 / 0.505 for regression. Rows marked "
        "\"(argmax)\" are the same weights read by the argmax, for comparison. Nothing was chosen "
        "on a "
        "test room.",
        "",
    ]
    mix = _load(E / "class_mix.json")
    if mix:
        parts += _class_mix_section(mix)
    sweep = _load(E / "loss_sweep.json")
    if sweep:
        parts += _sweep_section(sweep)
    parts += _eval_section(
        E,
        "Table I: living test rooms, depth camera",
        "table1_living_depth",
        PAPER_TABLE_I,
        "The variants (Reg-UNet MSE / BCE, Reg-GAN, Class-GAN, ProxMaP-4ep) are session 2's "
        "files, "
        "trained on version-1 rooms for 4 epochs with the plain losses and re-scored here; they "
        "were "
        "not retrained.",
    )
    parts += _eval_section(
        E,
        "Table II: apartment test flats (never trained on), depth camera",
        "table2_apartment_depth",
        PAPER_TABLE_II,
    )
    path_view_note = (
        "The same test poses as above (`models/datasets/pv/*_test`: the version 2 test manifests "
        "with the path views), with targets that also fuse views from the robot's own way (1 and "
        "0.5 m behind, turned by 0, +-45 and +-90 degrees, 1 and 2 m ahead), so the strip beside "
        "and ahead of the robot that a turn leaves unseen has truth: what the shipped depth model "
        "was fine-tuned on. ProxMaP [proxmap_3view] is the three-view model it was fine-tuned "
        f"from (`git show f8dee19:models/{profile('depth').model_file}`)."
    )
    parts += _eval_section(
        E,
        "Table I on path-view targets: living test rooms, depth camera",
        "table1_living_depth_pv",
        None,
        path_view_note,
    )
    parts += _eval_section(
        E,
        "Table II on path-view targets: apartment test flats, depth camera",
        "table2_apartment_depth_pv",
        None,
        path_view_note,
    )
    for fov in (90, 180, 360):
        parts += _eval_section(
            E,
            f"Laser, living test rooms, {fov} degree field of view",
            f"laser_living_{fov}",
            None,
            "Test scans: fixed field of view, 0.25 degree step, 10 m range, no noise (living).",
        )
    for fov in (90, 360):
        parts += _eval_section(
            E,
            f"Laser, apartment test flats, {fov} degree field of view",
            f"laser_apartment_{fov}",
            None,
            "Apartment laser noise: 15 mm, 1% dropouts.",
        )

    parts += _budgets_section(Path(models_dir))
    lat = E / "latency.txt"
    if lat.is_file():
        parts += [
            "## Latency of the default model",
            "",
            "`GridPredictor.predict` (int8 counts in, classes and both "
            "probability grids out), pre- and post-processing included, against the paper-size "
            "UNet in "
            "the same run:",
            "",
            "```",
            lat.read_text().strip(),
            "```",
            "",
        ]
    parts += targets_section(E)
    table3 = E / "table3.md"  # Table III's summary, written from the `proxmap navigate` runs
    if table3.is_file():
        parts += [table3.read_text().rstrip(), ""]
    if notes:
        parts += ["## Notes", ""] + [f"- {n}" for n in notes] + [""]
    return "\n".join(parts) + "\n"


def _class_mix_section(mix: dict[str, Any]) -> list[str]:
    """The target class mix of every dataset (``class_mix``'s JSON)."""
    parts: list[str] = []
    parts += [
        "## The data: class mix of the targets",
        "",
        "`living` generator version 2 (`sim/world.py`): cluttered rooms (partial walls, loose "
        "chairs "
        "and stools on legs, more plants, benches, low shelves, small tables, boxes, baskets, "
        "toys, "
        "shoes and cushions on the floor, narrower passages). Version 1 manifests still "
        "regenerate "
        "their worlds bit for bit (`make_world(version=1)`), and the bundled simulator bags "
        "are "
        "pinned to version 1's room 21. The apartment domain is unchanged.",
        "",
        "| dataset | generator | pairs | occupied / all cells | occupied / known cells | "
        "known / all | "
        "occupied / evaluation cells |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for name, r in mix.items():
        parts.append(
            f"| `{r['path']}` | v{r['generator_version']} | {r['pairs']} | "
            f"{pct(r['occupied_all'])} | "
            f"{pct(r['occupied_known'])} | {pct(r['known_all'])} | "
            f"{pct(r['occupied_evaluation'])} |"
        )
    parts += [
        "",
        "The issue's goal of >= 5% occupied over *all* cells (AI2THOR ~7%, inferred from the "
        "paper's precision / recall) is not reached: a camera 0.5 m up sees the sides of "
        "obstacles, "
        "which project to lines one cell (2 cm) thick, and the known area is a quarter of the "
        "grid; "
        "the share of the *known* cells (the evaluation's denominator) is above 5%.",
        "",
    ]
    return parts


def _sweep_section(sweep: list[dict[str, Any]]) -> list[str]:
    """The loss sweep on validation (``loss_sweep``'s JSON)."""
    parts: list[str] = []
    parts += [
        "## The loss, chosen on validation",
        "",
        "Four short ProxMaP runs on the first 1200 training pairs (all four at once, one "
        "thread each, "
        "the same wall-clock budget), each calibrated on the first 200 validation pairs; "
        "the objective is the decision rule's (mean of free, occupied and unknown F1, see "
        "`learning/calibration.py`). Validation rooms only:",
        "",
        "| run | class weights free/unknown/occupied | focal gamma | input-unknown weight | "
        "epochs | "
        "argmax: free / occupied / unknown F1, left unknown | with its rule: free / occupied "
        "/ unknown F1, "
        "left unknown | mean of the three F1 (rule) |",
        "| --- | --- | ---: | ---: | ---: | --- | --- | ---: |",
    ]
    for r in sweep:
        lo = r.get("loss") or {}
        a, v = r.get("argmax") or {}, r.get("with_rule") or {}

        def fmt(x: dict) -> str:
            f1s = " / ".join(pct(x.get(k)) for k in ("free_f1", "occupied_f1", "unknown_f1"))
            return f1s + f", {pct(x.get('left_unknown'))}"

        mean = (
            sum(v.get(k, 0) for k in ("free_f1", "occupied_f1", "unknown_f1")) / 3
            if v
            else float("nan")
        )
        w = lo.get("class_weights") or [1, 1, 1]
        parts.append(
            f"| {r['name']} | {' / '.join(f'{x:.3g}' for x in w)} | "
            f"{lo.get('focal_gamma', 0):g} | "
            f"{lo.get('inpaint_weight', 1):g} | {r['epochs']} | {fmt(a)} | {fmt(v)} | "
            f"{pct(mean)} |"
        )
    parts += [
        "",
        "Inverse-frequency weights (power 1) scored best and train the shipped models; the "
        "focal + "
        "input-unknown run was within noise of it.",
        "",
    ]
    return parts


def _eval_section(
    E: Path, title: str, key: str, paper: dict[str, tuple[float, ...]] | None, note: str = ""
) -> list[str]:
    """One evaluation's section: both protocols' tables and occupied F1 by distance."""
    r = _load(E / key / "results.json")
    if r is None:
        return [f"## {title}", "", f"(not evaluated: `{E / key}` is missing)", ""]
    ds = r["dataset"]
    every = f", every {ds['stride']}th pair" if ds.get("stride", 1) > 1 else ""
    out = [
        f"## {title}",
        "",
        f"Dataset `{ds['path']}`, {ds['pairs']} pairs{every}. {note}".rstrip(),
        "",
    ]
    if r.get("command"):
        out += ["```", r["command"], "```", ""]
    methods = {m: v for m, v in r["methods"].items() if not m.endswith("(forced free/occupied)")}
    out += [
        "(a) The paper's protocol (all cells, per-map normalised, averaged over maps)"
        + ("; the paper's own rows in italics:" if paper else ":"),
        "",
        markdown_paper_table({m: v["paper"] for m, v in methods.items()}, paper),
        "",
        "(b) Evaluation cells:",
        "",
        markdown_table({m: v["row"] for m, v in methods.items()}),
        "",
        "Occupied F1 by distance from the robot (evaluation cells):",
        "",
        markdown_distance_table({m: v["occupied_by_distance"] for m, v in methods.items()}),
        "",
        f"Sheet: [{E / key / 'sheet.png'}](../{E / key / 'sheet.png'}); all-cells confusion "
        "matrices: "
        f"[{E / key / 'results.md'}](../{E / key / 'results.md'}).",
        "",
    ]
    return out


def _budgets_section(models_dir: Path) -> list[str]:
    """Every model file's training budget and decision rule, from its config."""
    parts: list[str] = []
    parts += [
        "## Training budgets (every model file in models/)",
        "",
        "| model file | variant | train set (pairs) | loss | epochs run / best | wall time | "
        "threads | "
        "decision rule |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for f in sorted(Path(models_dir).glob("*.pt")) + sorted(
        (Path(models_dir) / "variants").glob("*.pt")
    ):
        c = read_checkpoint(f)["config"]
        t = c.get("training", {})
        loss = t.get("loss") or {}
        w = loss.get("class_weights")
        lname = ("focal " if loss.get("focal_gamma") else "") + (
            f"weighted ({'/'.join(f'{x:.3g}' for x in w)})" if w and w != [1, 1, 1] else "plain"
        )
        d = c.get("decision") or {}
        rule = (
            f"P(occ) >= {d['occupied_min_p']:.2f}, P(free) >= {d['free_min_p']:.2f}"
            if d.get("rule") == "thresholds"
            else "argmax"
            if c.get("task") == "classification"
            else "0.495 / 0.505"
        )
        parts.append(
            f"| `{f.relative_to(Path(models_dir).parent)}` | {c.get('variant')} | "
            f"`{t.get('data', {}).get('path')}` ({t.get('data', {}).get('pairs')}) | {lname} | "
            f"{t.get('epochs_trained')} / {t.get('best_epoch')} | {t.get('seconds', 0) / 60:.1f} "
            "min | "
            f"{t.get('threads')} | {rule} |"
        )
    parts += [""]
    return parts


def _row(r, method):
    return (r or {}).get("methods", {}).get(method)


def targets_section(E: Path) -> list[str]:
    """The targets the models are held to, checked against the numbers above (yes / no and by
    how much)."""
    out = [
        "## The issue's targets, checked",
        "",
        "| target | measured | met |",
        "| --- | --- | --- |",
    ]
    t1 = _load(E / "table1_living_depth" / "results.json")
    t2 = _load(E / "table2_apartment_depth" / "results.json")

    def add(name, value, ok):
        out.append(f"| {name} | {value} | {'yes' if ok else '**no**'} |")

    pm = _row(t1, "ProxMaP")
    nk = _row(t1, "Nearest known cell")
    if pm and nk:
        occ, free = pm["row"]["occupied"]["f1"], pm["row"]["free"]["f1"]
        add(
            "living depth, evaluation cells: occupied F1 >= 45% with free F1 >= 90%",
            f"occupied {pct(occ)}, free {pct(free)}",
            occ >= 0.45 and free >= 0.90,
        )
        add(
            "... above nearest-known on occupied F1",
            f"{pct(occ)} vs {pct(nk['row']['occupied']['f1'])}",
            occ > nk["row"]["occupied"]["f1"],
        )
        others = {
            m: v["row"]["occupied"]["f1"]
            for m, v in t1["methods"].items()
            if "model" in v and m != "ProxMaP" and not v.get("diagnostic")
        }
        if others:
            best = max(others, key=lambda m: others[m])
            add(
                "... above every variant on occupied F1",
                f"best variant {best} {pct(others[best])}",
                occ > others[best],
            )
        pa = pm["paper"]
        add(
            "living depth, paper's protocol: occupied F1 >= 76.1%",
            pct(pa["occupied"]["f1"]),
            pa["occupied"]["f1"] >= 0.761,
        )
        add(
            "living depth, paper's protocol: accuracy >= 92.4%",
            pct(pa["accuracy"]),
            pa["accuracy"] >= 0.924,
        )
    pm2, nk2 = _row(t2, "ProxMaP"), _row(t2, "Nearest known cell")
    if pm2 and nk2:
        add(
            "apartment depth: occupied F1 above nearest-known",
            f"{pct(pm2['row']['occupied']['f1'])} vs {pct(nk2['row']['occupied']['f1'])}",
            pm2["row"]["occupied"]["f1"] > nk2["row"]["occupied"]["f1"],
        )
    for fov in (90, 360):
        r = _load(E / f"laser_living_{fov}" / "results.json")
        lm = next(
            (
                v
                for m, v in (r or {}).get("methods", {}).items()
                if "model" in v and not v.get("diagnostic")
            ),
            None,
        )
        nk = _row(r, "Nearest known cell")
        if lm and nk:
            occ, free, left = (
                lm["row"]["occupied"]["f1"],
                lm["row"]["free"]["f1"],
                lm["row"]["left_unknown"],
            )
            nko = nk["row"]["occupied"]["f1"]
            add(
                f"laser living {fov} deg: occupied F1 >= nearest-known + 10 points",
                f"{pct(occ)} vs {pct(nko)}",
                occ >= nko + 0.10,
            )
            add(f"laser living {fov} deg: free F1 >= 95%", pct(free), free >= 0.95)
            add(f"laser living {fov} deg: left unknown <= 10%", pct(left), left <= 0.10)
    out.append("")
    return out

"""The paper's Tables I / II on a dataset: every model and the three non-learned fills.

``evaluate(data_dir, model_paths, out_dir)`` writes ``results.md`` (the table, the cell-set
definitions, the near-field report of ``near_field``, the all-cells confusion matrix of every
method), ``results.json`` (everything,
machine-readable) and ``sheet.png`` (input / target / each method on a few grids, the paper's
colours). Cell sets and scores are defined in ``metrics``.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch

from ..core import grid as g
from ..core.completion import DecisionRule, completed_classes
from ..data.shards import load_dataset, read_manifest
from . import metrics as M
from .near_field import markdown_near_field
from .checkpoint import CheckpointError, load_checkpoint
from .inference import geometry_from_config, predict_batch
from .pairs import dataset_geometry
from .unet import fuse_batchnorm

NO_PREDICTION = "No prediction (input)"
UNKNOWN_FREE = "Unknown -> free"
NEAREST_KNOWN = "Nearest known cell"

BASELINES: dict[str, Callable[[np.ndarray], np.ndarray]] = {
    NO_PREDICTION: lambda c: c,
    UNKNOWN_FREE: M.fill_unknown_free,
    NEAREST_KNOWN: M.nearest_known_fill,
}


def _model_label(config: dict[str, Any], path: Path, taken: set[str]) -> str:
    label = config.get("title") or config.get("name") or path.stem
    if label in taken:
        label = f"{label} [{path.stem}]"
    return label


FORCED = " (forced free/occupied)"
ARGMAX = " (argmax)"


def forced_choice(model, counts: torch.Tensor, task: str) -> np.ndarray:
    """Free or occupied for every cell, whichever the model finds likelier: a diagnostic that
    separates "knows what is there" from "knows whether the target will know it"."""
    _, p_free, p_occ = predict_batch(model, counts, task)
    return torch.where(p_occ > p_free, g.OCCUPIED, g.FREE).numpy()


def sensed_over(input_classes: np.ndarray, predicted: np.ndarray) -> np.ndarray:
    """The classes of the completed grid from class grids: every cell the input knows keeps the
    input's class, the rest the model's (``core.completion.completed_classes`` on counts, which
    ``evaluate`` applies: a count is non-zero exactly where its class is known)."""
    return np.where(np.asarray(input_classes) != g.UNKNOWN, input_classes, predicted)


def evaluate(
    data_dir,
    model_paths,
    out_dir,
    examples: int = 6,
    batch: int = 16,
    limit: int | None = None,
    threads: int | None = None,
    baselines: bool = True,
    progress: bool = True,
    command: str | None = None,
    forced: bool = False,
    stride: int = 1,
    argmax: bool = False,
    raw: bool = False,
) -> dict[str, Any]:
    """Score every model (with the decision rule its checkpoint carries) and the non-learned
    fills under both protocols (``metrics``): (a) the paper's per-map normalised confusion over
    all cells, (b) the evaluation cells with "left unknown", occupied F1 by distance band, and
    the near field ahead of the robot (``near_field``).
    ``forced`` / ``argmax`` add diagnostic rows: each model forced to free/occupied, or read by
    the argmax instead of its stored thresholds. Model rows are scored as the predictor
    publishes them, sensed cells laid over the model's (``completed_classes``); ``raw`` scores the
    network's own classes everywhere instead (only the paper's protocol can differ: the
    evaluation cells are unknown in the input)."""
    data_dir, out_dir = Path(data_dir), Path(out_dir)
    if threads:
        torch.set_num_threads(threads)
    data = load_dataset(data_dir)
    manifest = read_manifest(data_dir)
    inputs, targets = data["inputs"], data["targets"]
    if stride > 1:  # every stride-th pair: a subset that still spans every room
        inputs, targets = inputs[::stride], targets[::stride]
    if limit is not None:
        inputs, targets = inputs[:limit], targets[:limit]
    geometry = dataset_geometry(manifest, inputs.shape[1])

    models: dict[str, Any] = {}
    for path in map(Path, model_paths):
        model, config = load_checkpoint(path)
        if not geometry_from_config(config).matches(geometry):
            raise CheckpointError(
                f"{path} was trained on a {config.get('geometry')} grid, the dataset "
                f"{data_dir} has {geometry}"
            )
        label = _model_label(config, path, set(models))
        models[label] = (fuse_batchnorm(model.eval()), config, path)

    methods = (list(BASELINES) if baselines else []) + list(models)
    if forced:
        methods += [m + FORCED for m in models]
    if argmax:
        methods += [
            m + ARGMAX
            for m in models
            if models[m][1].get("task") == "classification"
            and not DecisionRule.from_config(models[m][1]).is_argmax
        ]
    scores = {m: M.ProtocolAccumulator(geometry) for m in methods}
    seconds = {m: 0.0 for m in methods}
    n = len(inputs)
    picks = (
        set(np.linspace(0, n - 1, min(examples, n)).round().astype(int).tolist())
        if examples
        else set()
    )
    sheet: dict[int, dict[str, np.ndarray]] = {k: {} for k in picks}

    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=n, desc=f"evaluate {data_dir.name}", unit="map", dynamic_ncols=True)
    for start in range(0, n, batch):
        idx = np.arange(start, min(start + batch, n))
        in_counts, tg_counts = inputs[idx], targets[idx]
        in_cls, tg_cls = g.counts_to_class(in_counts), g.counts_to_class(tg_counts)
        preds: dict[str, np.ndarray] = {}
        for name in methods:
            t0 = time.perf_counter()
            if name in BASELINES:
                preds[name] = BASELINES[name](in_cls)
            elif name.endswith(FORCED):
                model, config, _ = models[name[: -len(FORCED)]]
                preds[name] = forced_choice(model, torch.from_numpy(in_counts), config["task"])
            elif name.endswith(ARGMAX):
                model, config, _ = models[name[: -len(ARGMAX)]]
                preds[name] = predict_batch(
                    model, torch.from_numpy(in_counts), config["task"], DecisionRule()
                )[0].numpy()
            else:
                model, config, _ = models[name]
                preds[name] = predict_batch(
                    model,
                    torch.from_numpy(in_counts),
                    config["task"],
                    DecisionRule.from_config(config),
                )[0].numpy()
            if name not in BASELINES and not raw:
                preds[name] = completed_classes(in_counts, preds[name])
            seconds[name] += time.perf_counter() - t0
            scores[name].add(in_cls, tg_cls, preds[name])
        for k in map(int, idx):
            if k in sheet:
                j = k - start
                sheet[k] = {
                    "input": in_cls[j],
                    "target": tg_cls[j],
                    **{m: p[j] for m, p in preds.items()},
                }
        if bar is not None:
            bar.update(len(idx))
    if bar is not None:
        bar.close()

    results = {m: scores[m].result() for m in methods}
    cms = {m: scores[m].cms for m in methods}
    rows = {m: results[m]["row"] for m in methods}
    paper_rows = {m: results[m]["paper"] for m in methods}
    band_rows = {m: results[m]["occupied_by_distance"] for m in methods}
    near_rows = {m: results[m]["near_field"] for m in methods}
    result = {
        "dataset": {
            "path": str(data_dir),
            "pairs": int(n),
            "stride": stride,
            "generator": manifest.get("generator"),
            "split": manifest.get("split"),
            "manifest_keys": sorted(manifest),
        },
        "cell_sets": {
            "evaluation": "unknown in the input and free/occupied in the target "
            "(free/occupied P/R/F1, accuracy, left unknown)",
            "inpainting": "unknown in the input (unknown-class P/R/F1)",
            "all": "every cell (confusion matrix only)",
        },
        "protocols": {
            "paper": "per map: confusion over all cells / cells (sklearn normalize='all'), "
            "averaged "
            "over maps (the official test_classification.py)",
            "evaluation_cells": "confusion counts summed over the evaluation cells "
            "(free/occupied, "
            "accuracy, left unknown) and inpainting cells (unknown)",
            "distance": "occupied F1 on evaluation cells by distance from the robot",
            "near_field": "all cells of the completed grid in the bands and the robot-width "
            "corridor ahead: free precision / recall, false free (learning.near_field)",
        },
        "methods": {
            m: {
                "row": rows[m],
                "paper": paper_rows[m],
                "occupied_by_distance": band_rows[m],
                "near_field": near_rows[m],
                "decision": (
                    DecisionRule().to_config()
                    if m.endswith(ARGMAX)
                    else DecisionRule.from_config(models[m][1]).to_config()
                    if m in models
                    else None
                ),
                "confusion": {s: cms[m][s].tolist() for s in M.CELL_SETS},
                "ms_per_grid": 1e3 * seconds[m] / max(n, 1),
                **({"model": str(models[m][2]), "config": models[m][1]} if m in models else {}),
                **(
                    {"model": str(models[m[: -len(FORCED)]][2]), "diagnostic": True}
                    if m.endswith(FORCED)
                    else {}
                ),
                **(
                    {"model": str(models[m[: -len(ARGMAX)]][2]), "diagnostic": True}
                    if m.endswith(ARGMAX)
                    else {}
                ),
            }
            for m in methods
        },
        "command": command,
        "models_scored": "raw network classes"
        if raw
        else "completed grid (sensed cells laid over the model's)",
    }
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "results.json").write_text(json.dumps(result, indent=2, default=float) + "\n")
    (out_dir / "results.md").write_text(
        markdown_report(result, rows, cms, paper_rows, band_rows, near_rows) + "\n"
    )
    if sheet:
        write_sheet(out_dir / "sheet.png", sheet, methods)
    return result


def markdown_report(
    result: dict[str, Any], rows, cms, paper_rows=None, band_rows=None, near_rows=None
) -> str:
    ds = result["dataset"]
    every = f", every {ds['stride']}th pair" if ds.get("stride", 1) > 1 else ""
    parts = [f"# Evaluation on `{ds['path']}` ({ds['pairs']} pairs{every})", ""]
    if result.get("command"):
        parts += ["```", result["command"], "```", ""]
    if paper_rows:
        parts += [
            "## (a) The paper's protocol: all cells, per-map normalised confusion averaged over "
            "maps",
            "",
            M.markdown_paper_table(paper_rows),
            "",
        ]
    parts += [
        "## (b) Evaluation cells",
        "",
        M.markdown_table(rows),
        "",
        "Free / occupied figures and accuracy: evaluation cells (unknown in the input, known in "
        "the target; a cell left unknown is a miss). Unknown figures: inpainting cells (unknown "
        "in "
        "the input). Left unknown: share of evaluation cells a method did not fill.",
        "",
    ]
    if band_rows:
        parts += [
            "## Occupied F1 by distance from the robot (evaluation cells)",
            "",
            M.markdown_distance_table(band_rows),
            "",
        ]
    if near_rows:
        parts += ["## Near field ahead of the robot", "", markdown_near_field(near_rows), ""]
    first = next(iter(rows.values()))["cells"]
    parts += [
        f"Cells: {first['evaluation']} evaluation, {first['inpainting']} inpainting, "
        f"{first['all']} in all.",
        "",
        "## All-cells confusion matrices",
        "",
    ]
    for name, cm in cms.items():
        parts += [f"### {name}", "", M.markdown_confusion(cm["all"]), ""]
    return "\n".join(parts)


def write_sheet(path: Path, sheet: dict[int, dict[str, np.ndarray]], methods: list[str]) -> Path:
    from ..viz import classes_rgb, save_sheet

    columns = ["input", "target"] + [
        m for m in methods if m != NO_PREDICTION and not m.endswith((FORCED, ARGMAX))
    ]
    rows = [[classes_rgb(sheet[k][c]) for c in columns] for k in sorted(sheet)]
    titles = [c if len(c) < 22 else c[:20] + ".." for c in columns]
    return save_sheet(
        rows,
        path,
        titles=titles,
        row_labels=[f"pair {k}" for k in sorted(sheet)],
        footer="free blue, unknown green, occupied red; robot at the bottom, looking up",
    )


def merge_results(result_dirs, out_dir) -> dict[str, Any]:
    """One table from ``evaluate`` runs on the same dataset (e.g. the fills and fixed variants
    scored once, a retrained model scored later with ``baselines=False``): methods in the order
    given, ``results.json`` and ``results.md`` rewritten; the runs' commands are all kept."""
    results = [json.loads((Path(d) / "results.json").read_text()) for d in result_dirs]
    first = results[0]
    for r, d in zip(results[1:], result_dirs[1:]):
        if (r["dataset"]["path"], r["dataset"]["pairs"], r["dataset"].get("stride")) != (
            first["dataset"]["path"],
            first["dataset"]["pairs"],
            first["dataset"].get("stride"),
        ):
            raise ValueError(
                f"{d} scored another dataset ({r['dataset']['path']}, {r['dataset']['pairs']} "
                "pairs) "
                f"than {result_dirs[0]}"
            )
    merged = dict(first)
    merged["methods"] = {}
    for r in results:
        for name, v in r["methods"].items():
            # e.g. two ProxMaP files: the earlier one takes its file name
            if name in merged["methods"]:
                old = merged["methods"].pop(name)
                merged["methods"][f"{name} [{Path(old.get('model', 'earlier')).stem}]"] = old
            merged["methods"][name] = v
    merged["command"] = "\n".join(r["command"] for r in results if r.get("command"))
    rows = {m: v["row"] for m, v in merged["methods"].items()}
    cms = {
        m: {s: np.array(c) for s, c in v["confusion"].items()}
        for m, v in merged["methods"].items()
    }
    paper = {m: v["paper"] for m, v in merged["methods"].items()}
    bands = {m: v["occupied_by_distance"] for m, v in merged["methods"].items()}
    # runs written before the near-field report have none: the report then leaves it out
    near = {m: v.get("near_field") for m, v in merged["methods"].items()}
    near_rows = near if all(near.values()) else None
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "results.json").write_text(json.dumps(merged, indent=2, default=float) + "\n")
    (out_dir / "results.md").write_text(
        markdown_report(merged, rows, cms, paper, bands, near_rows) + "\n"
    )
    import shutil

    for d in result_dirs:  # the qualitative sheet of the run that drew one (the model's)
        if (Path(d) / "sheet.png").is_file() and Path(d).resolve() != out_dir.resolve():
            shutil.copyfile(Path(d) / "sheet.png", out_dir / "sheet.png")
    return merged


def main(argv=None) -> int:
    import argparse
    import sys

    parser = argparse.ArgumentParser(prog="python -m proxmap_ros.learning.evaluation")
    sub = parser.add_subparsers(dest="what", required=True)
    m = sub.add_parser("merge", help="merge evaluate outputs on the same dataset into one table")
    m.add_argument("dirs", nargs="+", type=Path)
    m.add_argument("--out", type=Path, required=True)
    args = parser.parse_args(argv)
    try:
        merge_results(args.dirs, args.out)
    except (OSError, ValueError, KeyError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(f"wrote {args.out / 'results.json'}, {args.out / 'results.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

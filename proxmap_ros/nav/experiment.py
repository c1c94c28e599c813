"""Table III: many episodes, several methods, worker processes, the summary and the pictures.

Every (method, episode) pair is one task; a task's result depends only on its method, episode and
``NavParams``, so the table is the same for any number of workers and any order. Methods are
compared on the same episodes, so gains over the Baseline are paired: the 95% interval resamples
episodes (with replacement) and recomputes the ratio of mean SCTs.
"""

from __future__ import annotations

import json
import math
import multiprocessing
import os
import platform
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from .episode import Episode, NavParams, make_episodes, run_episode
from .low_obstacles import episode_room
from .methods import METHODS

BASELINE = "baseline"


def machine() -> str:
    cpu = ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    gpu = "no GPU"
    return (
        f"{os.cpu_count()}-core {platform.machine()} CPU "
        f"({cpu or platform.processor() or 'unknown'}), {gpu}"
    )


def sct(successes, reference_times, times) -> float:
    """SCT = (1/N) sum S_i l_i / max(p_i, l_i) (Yokoyama et al., the paper's navigation metric)."""
    s = np.asarray(successes, dtype=np.float64)
    ell = np.asarray(reference_times, dtype=np.float64)
    p = np.asarray(times, dtype=np.float64)
    if s.size == 0:
        return float("nan")
    return float(np.mean(s * ell / np.maximum(p, ell)))


def paired_gain(
    method_sct: np.ndarray, baseline_sct: np.ndarray, resamples: int = 2000, seed: int = 0
) -> tuple[float, float, float]:
    """Relative gain mean(method) / mean(baseline) - 1 and its paired bootstrap 95% interval."""
    a = np.asarray(method_sct, dtype=np.float64)
    b = np.asarray(baseline_sct, dtype=np.float64)
    if a.size == 0 or b.mean() <= 0:
        return float("nan"), float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, a.size, size=(resamples, a.size))
    ma, mb = a[idx].mean(axis=1), b[idx].mean(axis=1)
    ratios = np.where(mb > 0, ma / np.where(mb > 0, mb, 1.0), np.nan) - 1.0
    lo, hi = np.nanpercentile(ratios, [2.5, 97.5])
    return float(a.mean() / b.mean() - 1.0), float(lo), float(hi)


# --- workers ------------------------------------------------------------------------------------

_STATE: dict[str, Any] = {}


def _init(params: NavParams, episodes: list[Episode], keep: set[int], pooled: bool) -> None:
    import torch

    if pooled:  # stop signals are the parent's; Pool's closing SIGTERM ends us quietly
        from ..shutdown import worker_init

        worker_init()
    torch.set_num_threads(1)
    _STATE.update(params=params, episodes=episodes, keep=keep)


def _work(task: tuple[str, int]) -> dict:
    name, index = task
    ep = _STATE["episodes"][index]
    started = time.perf_counter()
    r = run_episode(name, ep, _STATE["params"], keep_trajectory=index in _STATE["keep"])
    out = asdict(r)
    out["wall_s"] = time.perf_counter() - started
    return out


def run_tasks(
    methods: list[str],
    episodes: list[Episode],
    params: NavParams,
    workers: int = 1,
    progress: bool = True,
    keep: set[int] | None = None,
) -> list[dict]:
    """Results of every (method, episode), ordered by episode then method."""
    keep = set() if keep is None else set(keep)
    tasks = [(m, i) for i in range(len(episodes)) for m in methods]
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(tasks), desc="episodes x methods", unit="run", dynamic_ncols=True)
    results = []
    try:
        if workers <= 1:
            _init(params, episodes, keep, pooled=False)
            for t in tasks:
                results.append(_work(t))
                if bar:
                    bar.update()
        else:
            ctx = multiprocessing.get_context("fork")
            with ctx.Pool(
                workers, initializer=_init, initargs=(params, episodes, keep, True)
            ) as pool:
                for r in pool.imap(_work, tasks, chunksize=1):
                    results.append(r)
                    if bar:
                        bar.update()
    finally:
        if bar:
            bar.close()
    return results


# --- summary ------------------------------------------------------------------------------------


def summarise(results: list[dict], methods: list[str]) -> dict[str, dict]:
    by = {
        m: sorted((r for r in results if r["method"] == m), key=lambda r: r["episode"])
        for m in methods
    }
    base = by.get(BASELINE)
    table = {}
    for m, rows in by.items():
        if not rows:
            continue
        scts = np.array([r["sct"] for r in rows])
        row = {
            "label": METHODS[m].label,
            "n": len(rows),
            "sct": float(scts.mean()),
            "success": float(np.mean([r["success"] for r in rows])),
            "collisions": int(sum(r["collision"] for r in rows)),
            "collisions_at": [(r["episode"], r["collision_at"]) for r in rows if r["collision"]],
            "collision_speeds": [r.get("collision_speed", 0.0) for r in rows if r["collision"]],
            "mean_clearance": float(np.mean([r["mean_clearance"] for r in rows])),
            "min_clearance": float(np.min([r["min_clearance"] for r in rows])),
            "mean_speed": float(np.mean([r["mean_speed"] for r in rows])),
            "mean_time": float(np.mean([r["time"] for r in rows])),
            "mean_steps": float(np.mean([r["steps"] for r in rows])),
            "stalls": int(sum(r["stalls"] for r in rows)),
            "no_path": int(sum(r["no_path"] for r in rows)),
            "wall_s": float(sum(r.get("wall_s", 0.0) for r in rows)),
        }
        if base and m != BASELINE and len(base) == len(rows):
            g, lo, hi = paired_gain(scts, np.array([r["sct"] for r in base]))
            row.update(gain=g, gain_lo=lo, gain_hi=hi)
        table[m] = row
    return table


def markdown(table: dict[str, dict], title: str) -> str:
    lines = [
        f"### {title}",
        "",
        "| Method | N | SCT | gain over Baseline [95% CI] | success | collisions | "
        "mean / min clearance (m) | mean speed (m/s) | stalls |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for m, r in table.items():
        gain = (
            "-"
            if "gain" not in r
            else f"{100 * r['gain']:+.1f}% [{100 * r['gain_lo']:+.1f}, {100 * r['gain_hi']:+.1f}]"
        )
        lines.append(
            f"| {r['label']} | {r['n']} | {r['sct']:.3f} | {gain} | {100 * r['success']:.0f}% | "
            f"{r['collisions']} | {r['mean_clearance']:.2f} / {r['min_clearance']:.2f} | "
            f"{r['mean_speed']:.3f} | {r['stalls']} |"
        )
    hits = {m: r["collision_speeds"] for m, r in table.items() if r.get("collision_speeds")}
    if hits:
        # a collision ends an episode whatever its speed; how hard it hits is what the
        # governor's slowing where it cannot see is for
        lines += [
            "",
            "Speed at contact (m/s, mean / max): "
            + "; ".join(
                f"{table[m]['label']} {np.mean(v):.2f} / {np.max(v):.2f}" for m, v in hits.items()
            )
            + ".",
        ]
    return "\n".join(lines) + "\n"


def figure(path: Path, episode: Episode, rows: list[dict], params: NavParams, footer: str) -> None:
    """Every method's path over the true map of one episode, coloured by speed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection

    room = episode_room(episode.domain, episode.room, episode.obstacles, params)
    free = room.truth_free
    n = len(rows)
    cols = min(n, 4)
    nrows = int(math.ceil(n / cols))
    fig, axes = plt.subplots(nrows, cols, figsize=(3.6 * cols, 3.4 * nrows + 0.5), squeeze=False)
    extent = (
        free.origin_x,
        free.origin_x + free.free.shape[1] * free.resolution,
        free.origin_y,
        free.origin_y + free.free.shape[0] * free.resolution,
    )
    picture = np.where(free.clearance <= 0.0, 0.0, np.where(free.free, 1.0, 0.75))
    norm = plt.Normalize(0.0, params.max_speed)
    line = None
    for ax, r in zip(axes.ravel(), rows):
        ax.imshow(
            picture,
            origin="lower",
            extent=extent,
            cmap="gray",
            vmin=0,
            vmax=1,
            interpolation="nearest",
        )
        traj = np.array(r["trajectory"]) if r["trajectory"] else np.zeros((0, 4))
        if len(traj) > 1:
            seg = np.stack([traj[:-1, :2], traj[1:, :2]], axis=1)
            line = LineCollection(list(seg), cmap="viridis", norm=norm, linewidths=2.5)
            line.set_array(traj[1:, 3])
            ax.add_collection(line)
        _draw_low_obstacles(ax, episode)
        ax.plot(*episode.start, "o", color="tab:blue", ms=6)
        ax.plot(*episode.goal, "*", color="tab:red", ms=11)
        status = "success" if r["success"] else ("COLLISION" if r["collision"] else "failed")
        ax.set_title(
            f"{METHODS[r['method']].label}\nSCT {r['sct']:.2f}, {r['time']:.0f} s, {status}",
            fontsize=8,
        )
        ax.set_xticks([])
        ax.set_yticks([])
    for ax in axes.ravel()[n:]:
        ax.axis("off")
    if line is not None:
        fig.colorbar(line, ax=axes.ravel().tolist(), shrink=0.6, label="speed of the move (m/s)")
    fig.suptitle(
        f"{episode.setting} episode {episode.index} (room {episode.room}): start o, goal *",
        fontsize=10,
    )
    import textwrap

    fig.text(0.01, 0.005, "\n".join(textwrap.wrap(footer, 150)), fontsize=6, va="bottom")
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _draw_low_obstacles(ax, episode: Episode) -> None:
    """The episode's low obstacles in orange (they are black in the map, and small)."""
    from matplotlib.patches import Circle, Polygon

    for cx, cy, yaw, hx, hy, _, _ in episode.obstacles.boxes:
        c, s = math.cos(yaw), math.sin(yaw)
        corners = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
        pts = corners @ np.array([[c, s], [-s, c]]) + (cx, cy)
        ax.add_patch(Polygon(pts, closed=True, facecolor="tab:orange", edgecolor="none"))
    for cx, cy, r, _, _ in episode.obstacles.cylinders:
        ax.add_patch(Circle((cx, cy), r, facecolor="tab:orange", edgecolor="none"))


def non_default_settings(params: NavParams) -> dict[str, Any]:
    """Every navigation parameter that differs from ``NavParams()``, dotted (``law.min_scale``)."""

    def flat(d: dict[str, Any], prefix: str = "") -> dict[str, Any]:
        out: dict[str, Any] = {}
        for k, v in d.items():
            out.update(flat(v, f"{prefix}{k}.") if isinstance(v, dict) else {prefix + k: v})
        return out

    ours, default = flat(params.to_dict()), flat(NavParams().to_dict())
    return {k: v for k, v in ours.items() if default.get(k) != v}


def provenance(methods: list[str], params: NavParams) -> dict[str, Any]:
    """What made a table: the commit, each model file by sha256, the non-default settings."""
    from ..resources import file_sha256, source_commit
    from .methods import model_file

    models = {}
    for name in methods:
        m = METHODS[name]
        if m.model:
            path = model_file(m.model, params.models_dir)
            models[m.model] = file_sha256(path) if path.is_file() else "missing"
    return {
        "commit": source_commit(),
        "models_sha256": models,
        "non_default_settings": non_default_settings(params),
    }


def provenance_markdown(made_with: dict[str, Any]) -> str:
    models = ", ".join(f"`{k}` {v[:16]}" for k, v in made_with["models_sha256"].items())
    settings = ", ".join(
        f"`{k}={v}`" for k, v in made_with["non_default_settings"].items() if k != "models_dir"
    )
    return (
        f"\nMade with commit {made_with['commit']}; model files (sha256, first 16 hex digits): "
        f"{models or 'none'}; non-default settings: {settings or 'none'}.\n"
    )


def run_experiment(
    methods: list[str],
    setting: str,
    n: int,
    out_dir,
    seed: int = 0,
    workers: int = 1,
    params: NavParams = NavParams(),
    progress: bool = True,
    figures: int = 3,
    command: str | None = None,
) -> dict:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    made_with = provenance(methods, params)  # before the run: what the code was when it started
    episodes = make_episodes(setting, n, seed, params)
    keep = set(range(min(figures, n)))
    results = run_tasks(methods, episodes, params, workers, progress, keep)
    wall = time.perf_counter() - started
    table = summarise(results, methods)
    who = machine()
    footer = f"{command or 'proxmap navigate'} | {who}"
    title = f"Table III, setting {setting}: {n} episodes (seed {seed})"
    md = markdown(table, title)
    md += (
        f"\nWall time {wall:.0f} s with {workers} worker(s) on {who}; per method and 100 episodes "
        + ", ".join(f"{m} {100 * r['wall_s'] / max(r['n'], 1):.0f} s" for m, r in table.items())
        + " of one core.\n"
    )
    if command:
        md += f"\nCommand: `{command}`\n"
    md += provenance_markdown(made_with)
    (out / "results.md").write_text(md)
    episodes_json = [asdict(e) for e in episodes]
    rows = [{k: v for k, v in r.items() if k != "trajectory"} for r in results]
    doc = {
        "setting": setting,
        "n": n,
        "seed": seed,
        "methods": methods,
        "machine": who,
        "command": command,
        "workers": workers,
        "wall_s": wall,
        "params": params.to_dict(),
        "made_with": made_with,
        "table": table,
        "episodes": episodes_json,
        "results": rows,
    }
    (out / "results.json").write_text(json.dumps(doc, indent=1, default=float))
    for i in sorted(keep):
        figure(
            out / f"episode_{i:03d}.png",
            episodes[i],
            [r for r in results if r["episode"] == i],
            params,
            footer,
        )
    return doc

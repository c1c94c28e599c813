"""Model files for the predictor tests, made in the test run (no shipped model needed).

Not a test module by itself (it has no tests); the predictor test modules import it. The tiny
model is trained for a few steps on constructed corridors until it fills unknown cells with free
and occupied the way the scenes are built; the slow model is a wide, untrained UNet whose only
job is to be slower than the input.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import torch

from proxmap_ros.core.grid import PROXIMAL_GRID, GridGeometry, clip_counts
from proxmap_ros.learning.checkpoint import save_checkpoint
from proxmap_ros.learning.variants import build_model, encode_inputs, encode_targets


def corridor_scene(
    rng: np.random.Generator,
    geometry: GridGeometry = PROXIMAL_GRID,
    visible_columns: int | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """(observed counts, full counts) of a corridor straight ahead, seen up to ``visible_columns``.

    Free floor between two side walls, solid beyond them; the robot senses only the near part.
    """
    size = geometry.size
    half_width = int(rng.integers(size // 6, size // 3))
    centre = size // 2 + int(rng.integers(-size // 10, size // 10 + 1))
    rows = np.arange(size)[:, None]
    full = np.full(geometry.shape, 5, dtype=np.int32)
    inside = np.abs(rows - centre) < half_width
    full = np.where(inside, -4, full)
    full = np.broadcast_to(full, geometry.shape).copy()
    visible = (
        visible_columns if visible_columns is not None else int(rng.integers(size // 5, size // 2))
    )
    observed = full.copy()
    observed[:, visible:] = 0
    beyond_wall = np.abs(rows - centre) > half_width + 2
    observed[np.broadcast_to(beyond_wall, geometry.shape)] = 0  # walls hide what is behind them
    return clip_counts(observed), clip_counts(full)


def corridor_counts(rng, geometry=PROXIMAL_GRID, visible_columns=None) -> np.ndarray:
    return corridor_scene(rng, geometry, visible_columns)[0]


_TRAINED: dict[tuple[int, int], Path] = {}


def tiny_trained_model(path: Path, steps: int = 15, seed: int = 0) -> Path:
    """A width-4 ProxMaP UNet on the paper's grid, trained a few steps on corridors.

    Trained once per test run, on one thread (a few seconds; two threads were 7x slower on a
    2-core machine busy with other work); later calls copy the file.
    """
    done = _TRAINED.get((steps, seed))
    if done is not None and done.is_file():
        path.write_bytes(done.read_bytes())
        return path
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    model, config = build_model(
        "proxmap",
        width=4,
        pool=2,
        geometry=PROXIMAL_GRID,
        name="tiny",
        training={"data": "constructed corridors (test)", "steps": steps},
    )
    optimiser = torch.optim.Adam(model.parameters(), lr=1e-2)
    model.train()
    for _ in range(steps):
        scenes = [corridor_scene(rng) for _ in range(4)]
        observed = torch.from_numpy(np.stack([s[0] for s in scenes]))
        full = torch.from_numpy(np.stack([s[1] for s in scenes]))
        loss = torch.nn.functional.cross_entropy(
            model(encode_inputs(observed, "classification")),
            encode_targets(full, "classification"),
        )
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
    model.eval()
    torch.set_num_threads(threads)
    _TRAINED[(steps, seed)] = save_checkpoint(path, model, config)
    return path


def slow_model(path: Path) -> Path:
    """A wide full-resolution UNet: hundreds of ms per grid on a small CPU, untrained."""
    return save_checkpoint(path, *build_model("proxmap", width=32, pool=1, name="slow"))


def cpu_seconds() -> tuple[float, float]:
    """(busy CPU seconds of the whole machine, CPU seconds of this process) so far.

    Timing-sensitive asserts ("no grid skipped at 10 Hz") hold only when other processes leave
    the machine alone; tests measure that instead of hoping for it.
    """
    with open("/proc/stat") as stat:
        fields = [float(x) for x in stat.readline().split()[1:]]
    busy = (sum(fields) - fields[3] - fields[4]) / os.sysconf("SC_CLK_TCK")  # all but idle, iowait
    own = os.times()
    return busy, own.user + own.system


_ISOLATED = iter(range(10**6))


def isolated_names(kind: str = "predictor") -> tuple[str, str]:
    """(namespace, node name) of our own: another test run on this machine may share the ROS
    domain, and its nodes must neither feed nor answer ours (/diagnostics is global, so the node
    name must be unique too)."""
    k = next(_ISOLATED)
    return f"/{kind}_test_{os.getpid()}_{k}", f"{kind}_{os.getpid()}_{k}"

"""Inference latency of the default model, pre- and post-processing included, against the paper's
64-wide 256 x 256 UNet measured in the same run on the same threads.

    .venv/bin/python benchmarks/bench_inference.py [--model models/proxmap.pt] [--threads 2]
    .venv/bin/python benchmarks/bench_inference.py --sweep   # widths x resolutions, train + infer

The timed call is ``GridPredictor.predict(counts)``: int8 counts in, classes and both probability
grids out as numpy (what the predictor node does per message). Target: p50 <= 30 ms on 2 cores.
"""

from __future__ import annotations

import argparse
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from proxmap_ros.core import grid as g  # noqa: E402
from proxmap_ros.core.stats import LatencyStats  # noqa: E402
from proxmap_ros.learning.checkpoint import save_checkpoint  # noqa: E402
from proxmap_ros.learning.inference import GridPredictor  # noqa: E402
from proxmap_ros.learning.variants import build_model  # noqa: E402


def sample_counts(seed: int = 0) -> list[np.ndarray]:
    """Observed-looking grids: a floor wedge with walls, the rest unknown."""
    rng = np.random.default_rng(seed)
    grids = []
    ii, jj = np.indices(g.PROXIMAL_GRID.shape)
    for _ in range(8):
        c = np.zeros(g.PROXIMAL_GRID.shape, np.int8)
        reach = rng.integers(80, 200)
        wedge = (jj < reach) & (np.abs(ii - 128) < 0.6 * jj)
        c[wedge] = -rng.integers(1, 10, wedge.sum())
        c[(jj == reach) & (np.abs(ii - 128) < 0.6 * reach)] = 8
        grids.append(c)
    return grids


def time_predictor(predictor: GridPredictor, grids, repeats: int) -> dict[str, float]:
    for c in grids[:3]:
        predictor.predict(c)
    stats = LatencyStats(window=repeats)
    for k in range(repeats):
        t0 = time.perf_counter()
        predictor.predict(grids[k % len(grids)])
        stats.add(time.perf_counter() - t0)
    return stats.summary_ms()


def cpu_name() -> str:
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def sweep(threads: int, repeats: int) -> None:
    from proxmap_ros.learning.losses import reconstruction_loss
    from proxmap_ros.learning.unet import UNet, fuse_batchnorm

    print(
        "| width | UNet resolution | parameters | train maps/s (batch 8, fwd+bwd+Adam) | "
        "inference p50 ms |"
    )
    print("| ---: | --- | ---: | ---: | ---: |")
    for pool in (1, 2):
        for width in (8, 16, 32):
            net = UNet(3, 3, width=width, pool=pool)
            opt = torch.optim.Adam(net.parameters())
            x = torch.randn(8, 3, 256, 256)
            y = torch.randint(0, 3, (8, 256, 256))
            times = []
            for k in range(4):
                t0 = time.perf_counter()
                opt.zero_grad()
                reconstruction_loss(net(x), y, "ce", "classification").backward()
                opt.step()
                if k:
                    times.append(time.perf_counter() - t0)
            net.eval()
            fused = fuse_batchnorm(net)
            inf = LatencyStats()
            with torch.inference_mode():
                for k in range(repeats // 4 + 2):
                    t0 = time.perf_counter()
                    fused(x[:1])
                    if k > 1:
                        inf.add(time.perf_counter() - t0)
            params = sum(p.numel() for p in net.parameters())
            res = "256 x 256" if pool == 1 else "128 x 128 (2x2 pooled)"
            print(
                f"| {width} | {res} | {params:,} | {8 / np.median(times):.1f} | "
                f"{inf.summary_ms()['p50_ms']:.1f} |",
                flush=True,
            )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", type=Path, default=REPO / "models" / "proxmap.pt")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=100)
    parser.add_argument("--paper-repeats", type=int, default=10)
    parser.add_argument(
        "--sweep", action="store_true", help="also time widths 8/16/32 at 256 and 128"
    )
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    print(f"CPU: {cpu_name()}; torch {torch.__version__}; {args.threads} threads")
    grids = sample_counts()
    with tempfile.TemporaryDirectory() as tmp:
        if args.model.exists():
            default = GridPredictor(args.model, threads=args.threads)
            label = f"{args.model.name} ({default.config['network']})"
        else:
            path = save_checkpoint(
                Path(tmp) / "default.pt", *build_model("proxmap", width=8, pool=2)
            )
            default = GridPredictor(path, threads=args.threads)
            label = (
                f"untrained default architecture ({default.config['network']}; {args.model} not "
                "found)"
            )
        paper_path = save_checkpoint(
            Path(tmp) / "paper.pt", *build_model("proxmap", width=64, pool=1)
        )
        paper = GridPredictor(paper_path, threads=args.threads)
        ours = time_predictor(default, grids, args.repeats)
        big = time_predictor(paper, grids, args.paper_repeats)
    print(f"default model {label}")
    print(
        f"  predict() incl. pre/post-processing: p50 {ours['p50_ms']:.1f} ms, p95 "
        f"{ours['p95_ms']:.1f} ms"
        f"  (target p50 <= 30 ms) -> {'OK' if ours['p50_ms'] <= 30 else 'MISSED'}"
    )
    print(
        f"paper-size UNet (width 64, 256 x 256): p50 {big['p50_ms']:.1f} ms, p95 "
        f"{big['p95_ms']:.1f} ms"
    )
    print(f"ratio paper / default (p50): {big['p50_ms'] / ours['p50_ms']:.1f}x faster")
    if args.sweep:
        sweep(args.threads, args.repeats)
    return 0


if __name__ == "__main__":
    sys.exit(main())

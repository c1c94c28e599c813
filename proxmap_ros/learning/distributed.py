"""Data-parallel training under ``torchrun``: the few collective calls ``train()`` makes.

Each is a no-op in a single process, so the training loop reads the same either way.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np
import torch
from torch import nn


def _dist() -> Any:
    return (
        torch.distributed
        if torch.distributed.is_available() and torch.distributed.is_initialized()
        else None
    )


def rank() -> int:
    d = _dist()
    return d.get_rank() if d else 0


def world_size() -> int:
    d = _dist()
    return d.get_world_size() if d else 1


def all_sum(values: list[float] | np.ndarray, device: torch.device) -> np.ndarray:
    t = torch.as_tensor(np.asarray(values, dtype=np.float64), device=device)
    d = _dist()
    if d:
        d.all_reduce(t)
    return t.cpu().numpy()


def average_gradients(module: nn.Module) -> None:
    d = _dist()
    if not d:
        return
    world = d.get_world_size()
    for p in module.parameters():
        if p.grad is not None:
            d.all_reduce(p.grad)
            p.grad /= world


def setup_distributed(device_kind: str) -> bool:
    """Join the ``torchrun`` process group when launched by it (WORLD_SIZE > 1)."""
    if int(os.environ.get("WORLD_SIZE", "1")) <= 1 or _dist():
        return False
    backend = "nccl" if device_kind == "cuda" else "gloo"
    torch.distributed.init_process_group(backend=backend)
    return True

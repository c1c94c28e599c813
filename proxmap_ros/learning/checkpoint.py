"""Model files: a ``state_dict`` plus a JSON config, never a pickled model.

A file holds ``{"format", "format_version", "config_json", "state_dict", "extra"}``. The config
(a JSON string, so it stays JSON and loads without unpickling any class) says how to rebuild the
network: ``config["network"]`` is the UNet's ``describe()`` dict; it also carries the variant,
the class thresholds and the grid geometry the model was trained on, and a summary of the training
data. ``extra`` holds tensors and plain values a trainer needs to resume (optimiser state, the
discriminator, the epoch); shipped models leave it small. Loading uses
``torch.load(weights_only=True)``, so a file cannot run code, and a refactor of the classes cannot
break old files as long as the parameter names stay.
"""

from __future__ import annotations

import json
import os
import pickle
from pathlib import Path
from typing import Any

import torch
from torch import nn

from .errors import CheckpointError  # re-exported; defined apart so it imports cheaply
from .unet import build_network

FORMAT = "proxmap_ros.checkpoint"
FORMAT_VERSION = 1


def save_checkpoint(
    path, model: nn.Module, config: dict[str, Any], extra: dict[str, Any] | None = None
) -> Path:
    """Write ``model``'s weights with ``config``; atomic (temp file + rename), so a crash while
    saving never leaves a truncated file where a good one was."""
    path = Path(path)
    try:
        config_json = json.dumps(config, sort_keys=True)
    except (TypeError, ValueError) as err:
        raise CheckpointError(f"{path}: config is not JSON-serialisable: {err}") from err
    if "network" not in config:
        raise CheckpointError(f"{path}: config lacks 'network' (how to rebuild the model)")
    module: nn.Module = getattr(model, "module", model)  # DistributedDataParallel
    payload = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "config_json": config_json,
        "state_dict": {k: v.detach().cpu() for k, v in module.state_dict().items()},
        "extra": extra or {},
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    torch.save(payload, tmp)
    os.replace(tmp, path)
    return path


def _first_line(err: BaseException) -> str:
    """The first line of an error, without any advice to disable weights_only."""
    line = str(err).splitlines()[0] if str(err) else "no detail"
    return "no detail" if "weights_only" in line else line


def read_checkpoint(path) -> dict[str, Any]:
    """The raw payload with ``config`` decoded; for trainers that resume (they need ``extra``)."""
    path = Path(path)
    if path.is_dir():
        raise CheckpointError(f"model file {path} is a directory, not a model file")
    if not path.is_file():
        raise CheckpointError(f"model file {path} does not exist")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as err:
        # torch's own text advises loading with weights_only=False, which would run whatever code
        # the file carries: not advice to pass on about a file of unknown origin
        raise CheckpointError(
            f"{path} is not a proxmap checkpoint: it holds pickled Python objects, not only "
            "tensors and plain values (a whole model saved with torch.save, or another tool's "
            "file); refused, since unpickling them could run code"
        ) from err
    except Exception as err:  # truncated zip, not a torch file at all
        raise CheckpointError(
            f"{path} is not a readable proxmap checkpoint ({type(err).__name__}: "
            f"{_first_line(err)})"
        ) from err
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise CheckpointError(f"{path} is a torch file but not a proxmap checkpoint")
    if payload.get("format_version") != FORMAT_VERSION:
        raise CheckpointError(
            f"{path}: checkpoint format version {payload.get('format_version')!r}, "
            f"this build reads {FORMAT_VERSION}"
        )
    try:
        payload["config"] = json.loads(payload["config_json"])
    except (KeyError, TypeError, json.JSONDecodeError) as err:
        raise CheckpointError(f"{path}: config is missing or not JSON ({err})") from err
    if "state_dict" not in payload or "network" not in payload["config"]:
        raise CheckpointError(f"{path}: checkpoint lacks its state_dict or network description")
    return payload


def build_from_config(
    path, network: dict[str, Any], state_dict: dict[str, torch.Tensor]
) -> nn.Module:
    try:
        model = build_network(network)  # checks the architecture against sane bounds first
    except (TypeError, ValueError, KeyError) as err:
        raise CheckpointError(f"{path}: cannot build network {network}: {err}") from err
    try:
        model.load_state_dict(state_dict, strict=True)
    except RuntimeError as err:
        first = str(err).splitlines()
        raise CheckpointError(
            f"{path}: weights do not fit the network in its config "
            f"({' '.join(x.strip() for x in first[:3])})"
        ) from err
    return model


def load_checkpoint(path) -> tuple[nn.Module, dict[str, Any]]:
    """(model in eval mode on CPU, config). Raises ``CheckpointError`` naming the file."""
    payload = read_checkpoint(path)
    model = build_from_config(path, payload["config"]["network"], payload["state_dict"])
    model.eval()
    return model, payload["config"]

"""``proxmap export-onnx MODEL.pt``: the deployment artifact for the predictor's ONNX Runtime
backend.

The predictor (``backend:=onnxruntime``) uses ``MODEL.onnx`` beside the checkpoint when it was
exported from that very checkpoint (its sha256 is stored in the ONNX metadata), so a robot needs
only onnxruntime, not the exporter's ``onnx`` package; without the file it exports in memory.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from . import CliError

HELP = "export a model checkpoint to ONNX for the predictor's onnxruntime backend"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("model", type=Path, help="checkpoint (.pt) to export")
    parser.add_argument(
        "--out",
        type=Path,
        default=None,
        help="ONNX file to write (default: the checkpoint's path with .onnx, where the "
        "predictor looks for it)",
    )
    parser.add_argument("--force", action="store_true", help="replace an existing ONNX file")
    parser.add_argument(
        "--check",
        action="store_true",
        help="also run both backends on a test grid and report their largest difference "
        "(needs onnxruntime)",
    )


def main(args: argparse.Namespace) -> int:
    from ..learning.inference import GridPredictor
    from ..learning.onnx_backend import export_onnx_bytes, onnx_sidecar

    out = args.out or onnx_sidecar(args.model)
    if out.exists() and not args.force:
        raise CliError(f"'{out}' already exists; pass --force to replace it")
    predictor = GridPredictor(args.model, device="cpu")  # CheckpointError -> one line, exit 2
    try:
        graph = export_onnx_bytes(predictor, args.model)
    except RuntimeError as err:
        raise CliError(str(err)) from err
    tmp = out.with_name(f".{out.name}.tmp")
    tmp.write_bytes(graph)
    tmp.replace(out)
    print(f"wrote {out} ({len(graph) / 1e6:.1f} MB) from {args.model} ({predictor.name})")
    if args.check:
        import numpy as np
        import torch

        try:
            import onnxruntime
        except ImportError as err:
            raise CliError("--check needs the onnxruntime package") from err
        from ..learning.variants import encode_inputs

        rng = np.random.default_rng(0)
        counts = torch.from_numpy(
            rng.integers(-10, 11, size=(1,) + predictor.geometry.shape).astype(np.int8)
        )
        inputs = encode_inputs(counts, predictor.task)
        with torch.inference_mode():
            expected = predictor.model(inputs).numpy()
        session = onnxruntime.InferenceSession(graph, providers=["CPUExecutionProvider"])
        got = session.run(None, {"inputs": inputs.numpy()})[0]
        print(
            "largest |torch - onnxruntime| output difference on a random grid: "
            f"{np.abs(got - expected).max():.3g}"
        )
    return 0

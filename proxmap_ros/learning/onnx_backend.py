"""The ONNX Runtime backend of the predictor (optional: onnxruntime to run, onnx to export).

It lives beside ``GridPredictor`` because it is the same thing with another engine: the checkpoint,
its config, the decision rule and ``encode_inputs`` / ``decode_outputs`` stay the single source of
truth; only the network's forward pass moves to ONNX Runtime. No rclpy.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..core.errors import InputRejected

ONNX_SHA_KEY = "proxmap_checkpoint_sha256"


def file_sha256(path: Path) -> str:
    import hashlib

    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def onnx_sidecar(model: Path) -> Path:
    """Where ``proxmap export-onnx`` puts a checkpoint's ONNX export: next to it, ``.onnx``."""
    return model.with_suffix(".onnx")


def export_onnx_bytes(predictor, checkpoint: Path) -> bytes:
    """The predictor's network (BatchNorm already folded) as an ONNX model, tagged with the
    checkpoint's sha256 so a stale export is recognised. Needs the ``onnx`` package."""
    import io
    import warnings

    import torch

    try:
        import onnx
    except ImportError as err:
        raise RuntimeError(
            "exporting to ONNX needs the 'onnx' package (pip install onnx)"
        ) from err
    from .variants import encode_inputs

    example = encode_inputs(
        torch.zeros((1,) + predictor.geometry.shape, dtype=torch.int8), predictor.task
    )
    buffer = io.BytesIO()
    model = predictor.model.to("cpu").eval()
    with warnings.catch_warnings():
        # tracer warnings about shape checks that are constant here
        warnings.simplefilter("ignore")
        torch.onnx.export(
            model,
            (example,),
            buffer,  # type: ignore[arg-type]
            dynamo=False,
            opset_version=17,
            input_names=["inputs"],
            output_names=["outputs"],
        )
    proto = onnx.load_from_string(buffer.getvalue())
    entry = proto.metadata_props.add()
    entry.key, entry.value = ONNX_SHA_KEY, file_sha256(checkpoint)
    return proto.SerializeToString()


class OnnxGridPredictor:
    """``GridPredictor``'s interface with the network run by ONNX Runtime.

    The checkpoint is still loaded (and validated) through ``GridPredictor``: its config, grid
    geometry and the shared ``encode_inputs``/``decode_outputs`` stay the single source of truth;
    only the network's forward pass moves to ONNX Runtime (faster than torch for the network alone
    on one CPU thread; end to end it did not beat torch on a busy 2-core machine). The ONNX
    graph is the ``export-onnx`` file next to the checkpoint if it was exported from this very
    checkpoint, else an export made in memory at start-up.
    """

    def __init__(self, path, threads: int | None = None):
        import onnxruntime

        from .inference import GridPredictor

        self.path = Path(path)
        base = GridPredictor(self.path, device="cpu", threads=threads)
        self.config, self.name, self.task, self.geometry = (
            base.config,
            base.name,
            base.task,
            base.geometry,
        )
        self.rule = base.rule
        options = onnxruntime.SessionOptions()
        options.intra_op_num_threads = int(threads or 0)
        options.inter_op_num_threads = 1
        options.graph_optimization_level = onnxruntime.GraphOptimizationLevel.ORT_ENABLE_ALL
        # ORT's workers busy-wait for work by default: on a robot's few cores that steals the CPU
        # the mapper and the other nodes need
        options.add_session_config_entry("session.intra_op.allow_spinning", "0")
        sidecar = onnx_sidecar(self.path)
        if sidecar.is_file():
            # onnxruntime's errors are plain Exception subclasses (InvalidProtobuf, Fail, ...)
            try:
                self.session = onnxruntime.InferenceSession(
                    sidecar.read_bytes(), options, providers=["CPUExecutionProvider"]
                )
            except Exception as err:
                raise ValueError(
                    f"'{sidecar}' is not a usable ONNX file ({str(err).splitlines()[0]}); "
                    "re-export it with `proxmap export-onnx --force` or delete it"
                ) from err
            tag = self.session.get_modelmeta().custom_metadata_map.get(ONNX_SHA_KEY)
            if tag != file_sha256(self.path):
                raise ValueError(
                    f"'{sidecar}' was not exported from '{self.path}' (checkpoint hash differs); "
                    "re-export it with `proxmap export-onnx --force` or delete it"
                )
            self.source = str(sidecar)
        else:
            self.session = onnxruntime.InferenceSession(
                export_onnx_bytes(base, self.path), options, providers=["CPUExecutionProvider"]
            )
            self.source = "in-memory export"

    def predict(self, counts: np.ndarray):
        import torch

        from .inference import Prediction
        from .variants import decode_outputs, encode_inputs

        counts = np.asarray(counts)
        if counts.shape != self.geometry.shape:
            raise InputRejected(
                "grid_shape",
                f"model {self.name} expects a {self.geometry.shape} grid, got {counts.shape}",
            )
        tensor = torch.from_numpy(np.ascontiguousarray(counts, dtype=np.int8))[None]
        outputs = self.session.run(None, {"inputs": encode_inputs(tensor, self.task).numpy()})[0]
        classes, p_free, p_occ = decode_outputs(torch.from_numpy(outputs), self.task, self.rule)
        return Prediction(
            classes=classes[0].numpy(),
            p_free=p_free[0].numpy().astype(np.float32, copy=False),
            p_occupied=p_occ[0].numpy().astype(np.float32, copy=False),
        )

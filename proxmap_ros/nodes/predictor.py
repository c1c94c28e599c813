"""predictor: online ProxMaP completion of the observed proximal grid.

The paper predicted offline "due to the prediction latency". This node runs the model on every
grid it can and never falls behind: the subscription only drops the newest grid into a one-slot
mailbox and wakes the node's inference thread. A grid that arrives while the model is still busy
replaces the waiting one, and the replaced grid is counted as skipped, so a slow CPU costs rate,
never latency or memory. The model runs on a thread of the node's own, not in an executor
callback, so the node needs no MultiThreadedExecutor (whose wake-up stalls cost tens to hundreds
of milliseconds, see ``ros.executors.PerNodeExecutors``): ``rclpy.spin`` serves it.

What is published (both with the input's header, so stamps and frames pass through unchanged):

``proxmap/predicted``
    Sensed cells (input value != -1) keep their input value exactly: the paper gives sensed
    cells preference. Unsensed cells take the model's class: -1 where the model says unknown,
    otherwise ``round(100 * q)`` with ``q = P(occupied) / (P(occupied) + P(free))`` (the model's
    belief normalised over the two known classes), clamped so the value classifies as the model's
    class under core.grid's thresholds by either decoding (``decode_prob`` and ``decode_counts``):
    predicted-free cells are at most ``encode_counts(-1)`` (48) and predicted-occupied cells at
    least ``encode_counts(+1)`` (52).
``proxmap/free_confidence``
    How sure each cell is to be free, 0..100 (``core.completion.ConfidenceMapping``): a sensed
    free cell from its evidence count (``confidence.sensed_free_min`` for one point, up to 100), a
    predicted free cell from the model's P(free) capped at ``confidence.predicted_free_max``, so a
    sensed free cell is never less trusted than a predicted one; sensed occupied cells at most 48;
    -1 where the model predicts an obstacle (``confidence.predicted_obstacles_stop`` false, the
    default: only sensed obstacles stop the robot, a predicted one slows it), says unknown, or has
    no coverage (outside its grid on the resampling path).
"""

from __future__ import annotations

import importlib.util
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING, Callable

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from nav_msgs.msg import OccupancyGrid

from ..core.cache import GeometryCache
from ..core.completion import CONFIDENCE_PARAMETERS, GridResampler, complete, model_wire
from ..core.errors import InputRejected
from ..core.grid import MAX_GRID_CELLS, GridGeometry, decode_counts
from ..core.grid_params import GRID_PARAMETERS, geometry_of
from ..core.params import Param, ParamTable, qos_rows
from ..core.stats import LatencyStats, RateMeter
from ..inputs import DEFAULT_INPUT, profile
from ..ros.diagnostics import NodeDiagnostics, TopicMonitor
from ..ros.errors import StartupError
from ..ros.grid_msgs import check_grid_cells, grid_from_msg, grid_msg
from ..ros.lifecycle import ManagedNode
from ..ros.parameters import declare_table
from ..ros.qos import qos_profile
from ..ros.run import run_node

if TYPE_CHECKING:  # onnxruntime is imported when it runs a model, not with the module
    from ..learning.onnx_backend import OnnxGridPredictor

#: 64 MiB of resampler tables: two of the largest allowed geometries, dozens of ordinary ones
RESAMPLE_CACHE_BYTES = 64 << 20
#: a new geometry costs a resampler build (tens of ms, about 0.3 s at the cell limit): one a second
#: on average, bursts of four; a publisher whose geometry changes every grid gets the rest refused
RESAMPLE_REBUILDS_PER_S = 1.0


def default_model_path() -> Path:
    """The packaged model of the default input (share directory of an install, else the
    checkout's models/); the chain launchers pick the model of their input (``inputs.py``)."""
    return profile(DEFAULT_INPUT).model_path()


#: The predictor's parameters, all fixed at start-up: its own rows, the grid it expects from the
#: mapper (``core.grid_params``) and the free-confidence mapping (``core.completion``).
PARAMETERS = (
    ParamTable(
        (
            Param(
                "model",
                str(default_model_path()),
                "model checkpoint (.pt); the chain launchers pick the model of their input "
                "(proxmap_ros/inputs.py)",
                read_only=True,
                doc_default=f"packaged `models/{profile(DEFAULT_INPUT).model_file}` "
                "(share directory)",
            ),
            Param(
                "device",
                "auto",
                "where the model runs (auto = cuda if available)",
                choices=("cpu", "cuda", "auto"),
                read_only=True,
            ),
            Param(
                "threads",
                0,
                "intra-op threads of torch / ONNX Runtime (0 = their default)",
                min_value=0,
                max_value=256,
                read_only=True,
            ),
            Param(
                "backend",
                "torch",
                "what runs the network: torch, or onnxruntime (CPU only; needs the onnxruntime "
                "package, and onnx too unless `proxmap export-onnx` wrote the .onnx beside the "
                "model)",
                choices=("torch", "onnxruntime"),
                read_only=True,
            ),
            Param(
                "publish_confidence",
                True,
                "also publish proxmap/free_confidence",
                read_only=True,
            ),
            Param(
                "resample_mismatched",
                True,
                "resample grids whose geometry differs from the model's onto the model grid and "
                "back (false: reject them)",
                read_only=True,
            ),
            Param(
                "frame_id",
                "base_link",
                "frame of the mapper's grids (its frame_id); grids in other frames are still "
                "predicted (the model is ego-centric) but must have the mapper's geometry",
                read_only=True,
            ),
        )
    )
    + GRID_PARAMETERS
    + ParamTable(
        (
            Param(
                "max_grid_cells",
                MAX_GRID_CELLS,
                "grids with more cells (width x height) are refused as grid_too_large before any "
                "work",
                min_value=64,
                max_value=1 << 26,
                read_only=True,
            ),
            Param(
                "resample.cache_max_bytes",
                RESAMPLE_CACHE_BYTES,
                "memory for cached resampler tables (one per grid geometry) [bytes]; least "
                "recently used ones are evicted beyond it",
                min_value=0,
                max_value=1 << 40,
                read_only=True,
            ),
            Param(
                "resample.max_rebuilds_per_s",
                RESAMPLE_REBUILDS_PER_S,
                "resamplers for new grid geometries built per second on average (bursts of 4); "
                "grids needing more are refused as geometry_churn [1/s]",
                min_value=0.001,
                max_value=1e6,
                read_only=True,
            ),
        )
    )
    + CONFIDENCE_PARAMETERS
    + ParamTable(
        (
            # Depth 5 is only a transport buffer for intake hiccups: the one-grid mailbox decides
            # what is processed and counts every grid it drops (a DDS-side drop could not be)
            *qos_rows("input", "reliable", 5),
            *qos_rows("predicted", "reliable", 1),
            *qos_rows("free_confidence", "reliable", 1),
        )
    )
)


def describe(geometry: GridGeometry) -> str:
    return (
        f"{geometry.size}x{geometry.size} cells at {geometry.resolution:.6g} m, origin "
        f"({geometry.origin_x:.6g}, {geometry.origin_y:.6g})"
    )


class LatestGrid:
    """A mailbox of one: the newest grid waits; one it replaces unprocessed counts as skipped."""

    def __init__(self):
        self._ready = threading.Condition()
        self._item: tuple[OccupancyGrid, float] | None = None
        self.skipped = 0

    def put(self, msg: OccupancyGrid, received: float) -> bool:
        """Store ``msg`` and wake the waiter; True if it replaced one never processed."""
        with self._ready:
            replaced = self._item is not None
            if replaced:
                self.skipped += 1
            self._item = (msg, received)
            self._ready.notify()
            return replaced

    def take(self) -> tuple[OccupancyGrid, float] | None:
        with self._ready:
            item, self._item = self._item, None
            return item

    def wait(self, stop: Callable[[], bool]) -> tuple[OccupancyGrid, float] | None:
        """Block until a grid waits (and take it) or ``stop()`` holds (None); see ``wake``."""
        with self._ready:
            self._ready.wait_for(lambda: self._item is not None or stop())
            if stop():
                return None
            item, self._item = self._item, None
            return item

    def wake(self) -> None:
        """Make a waiter re-check its stop condition."""
        with self._ready:
            self._ready.notify_all()


# --- the node --------------------------------------------------------------------------------


class PredictorNode(ManagedNode):
    """Subscribes ``proxmap/observed``; publishes ``proxmap/predicted`` and
    ``proxmap/free_confidence``.

    Constructible in-process for composition: ``PredictorNode(model='x.pt', device='cpu')`` or
    ``PredictorNode(parameter_overrides={'qos.input.depth': 1})``. Any executor spins it: grids
    keep arriving, and older ones keep being skipped, while the inference thread runs the model.
    ``destroy_node()`` stops that thread.
    """

    NODE_NAME = "predictor"

    def setup(self) -> None:
        """Parameters, the model, publishers, the inference thread and the subscription.

        Run by the configure transition (``ros.lifecycle.ManagedNode``).
        """
        values = declare_table(self, PARAMETERS)
        self.publish_confidence = values["publish_confidence"]
        self.resample_mismatched = values["resample_mismatched"]
        self.frame_id = values["frame_id"]
        self.mapper_geometry = geometry_of(values)
        self.max_grid_cells = values["max_grid_cells"]
        self._resamplers = GeometryCache(
            max_bytes=values["resample.cache_max_bytes"],
            rebuilds_per_s=values["resample.max_rebuilds_per_s"],
            what="grid geometry",
        )
        try:
            self.mapping = PARAMETERS.settings(values)
        except ValueError as err:
            raise StartupError(str(err)) from err

        self.model_path = Path(values["model"]).expanduser()
        self.predictor = self._load_model(
            self.model_path, values["device"], values["threads"] or None, values["backend"]
        )
        self.model_geometry: GridGeometry = self.predictor.geometry
        if not self.resample_mismatched and not self.mapper_geometry.matches(self.model_geometry):
            raise StartupError(
                f"the grid parameters describe {describe(self.mapper_geometry)} but model "
                f"'{self.model_path}' was trained on {describe(self.model_geometry)}; "
                "set resample_mismatched:=true or use a model trained on this grid"
            )

        self.diag = NodeDiagnostics(self, hardware_id=self.predictor.name)
        self.inference = LatencyStats()
        self.skip_rate = RateMeter()
        self.mailbox = LatestGrid()
        self.resampled = 0
        self.diag.values.update(self._resamplers.figures("resampler_cache"))
        self.monitor = TopicMonitor(self, self.diag, "observed")
        self.diag.values.update(
            {
                "model": self.predictor.name,
                "model_path": str(self.model_path),
                "device": self.device,
                "backend": self.backend,
                "skipped_grids": lambda: self.mailbox.skipped,
                "resampled_grids": lambda: self.resampled,
                "inference_p50_ms": lambda: f"{1e3 * self.inference.percentile(50):.2f}",
                "inference_p95_ms": lambda: f"{1e3 * self.inference.percentile(95):.2f}",
            }
        )

        self.pub_predicted = self.create_publisher(
            OccupancyGrid, "proxmap/predicted", qos_profile(values, "predicted")
        )
        self.pub_confidence = (
            self.create_publisher(
                OccupancyGrid, "proxmap/free_confidence", qos_profile(values, "free_confidence")
            )
            if self.publish_confidence
            else None
        )
        # Intake must keep running (and replacing the waiting grid) while the model is busy, so
        # the model runs on a thread of its own, woken through the mailbox.
        self._stopping = False
        self.inference_thread = threading.Thread(
            target=self._inference_loop, daemon=True, name=f"{self.get_name()}-inference"
        )
        self.inference_thread.start()
        self.sub = self.create_subscription(
            OccupancyGrid, "proxmap/observed", self._on_grid, qos_profile(values, "input")
        )
        self.diag.set_status(
            DiagnosticStatus.OK, f"waiting for grids; model {self.predictor.name} on {self.device}"
        )
        self.get_logger().info(
            f"model '{self.model_path}' ({self.predictor.name}) on {self.device} with "
            f"{self.backend}"
            + (f" ({self.predictor.source})" if self.backend == "onnxruntime" else "")
            + f", {describe(self.model_geometry)}"
        )

    # -- start-up --

    def _load_model(self, path: Path, device: str, threads: int | None, backend: str = "torch"):
        import torch

        from ..learning.checkpoint import CheckpointError
        from ..learning.inference import GridPredictor

        if device == "auto":
            device = "cuda" if torch.cuda.is_available() and backend == "torch" else "cpu"
        elif device == "cuda" and backend != "torch":
            raise StartupError(
                f"backend '{backend}' runs on the CPU only; use device:=cpu or backend:=torch"
            )
        elif device == "cuda" and not torch.cuda.is_available():
            raise StartupError(
                "device 'cuda' requested but torch sees no CUDA device; use device:=cpu or auto"
            )
        self.device = device
        self.backend = backend
        if path.is_dir():
            raise StartupError(f"model file '{path}' is a directory, not a model file")
        if not path.is_file():
            raise StartupError(
                f"model file '{path}' does not exist"
                + (
                    " (the packaged default; train one with `proxmap train` or set the "
                    "'model' parameter)"
                    if path == default_model_path()
                    else ""
                )
            )
        predictor: GridPredictor | OnnxGridPredictor
        try:
            if backend == "onnxruntime":
                if importlib.util.find_spec("onnxruntime") is None:
                    raise StartupError(
                        "backend 'onnxruntime' needs the onnxruntime package "
                        "(pip install onnxruntime) or backend:=torch"
                    )
                try:
                    from ..learning import onnx_backend

                    predictor = onnx_backend.OnnxGridPredictor(path, threads=threads)
                except (RuntimeError, ValueError) as err:  # no onnx to export with, stale .onnx
                    raise StartupError(f"backend 'onnxruntime' for '{path}': {err}") from err
            else:
                predictor = GridPredictor(str(path), device=device, threads=threads)
        except CheckpointError as err:
            raise StartupError(str(err)) from err
        # The first forward pass allocates and picks kernels; pay for it now, not on the first
        # grid.
        empty = np.zeros(predictor.geometry.shape, dtype=np.int8)
        for _ in range(2):
            predictor.predict(empty)
        return predictor

    # -- callbacks --

    def _on_grid(self, msg: OccupancyGrid) -> None:
        self.diag.input_rate.tick()
        # grids lost in transport (a stalled node's backlog, a full queue), which the mailbox's
        # skipped count cannot see
        self.monitor.on_message(msg.header.stamp)
        if self.mailbox.put(msg, time.monotonic()):
            self.skip_rate.tick()

    def _inference_loop(self) -> None:
        while True:
            item = self.mailbox.wait(lambda: self._stopping)
            if item is None:
                return
            try:
                self._predict_and_publish(*item)
            except Exception as err:  # noqa: BLE001 - the thread must outlive one bad grid
                if self._stopping or not self.context.ok():
                    return  # shutting down: publishing fails, and that is no news
                self.diag.drop("inference_error", f"prediction failed, grid dropped: {err!r}")

    def on_time_jump(self, delta_s: float) -> None:
        self.mailbox.take()  # a grid from before the jump is not worth predicting after it

    def teardown(self) -> None:
        """Stop the inference thread: on destroy_node, and on a managed node's cleanup."""
        thread = getattr(self, "inference_thread", None)
        if thread is None:  # a managed node never configured
            return
        self._stopping = True
        self.mailbox.wake()
        thread.join(timeout=10.0)

    def destroy_node(self) -> None:
        self.teardown()
        super().destroy_node()

    def _predict_and_publish(self, msg: OccupancyGrid, received: float) -> None:
        try:
            predicted, confidence, geometry = self.process(msg)
        except InputRejected as err:
            self.diag.reject(err)
            return
        # the governor's input first; the predicted grid is the answer a lock-step replay waits for
        if self.pub_confidence is not None:
            self.pub_confidence.publish(grid_msg(confidence, geometry, msg.header))
        self.pub_predicted.publish(grid_msg(predicted, geometry, msg.header))
        self.diag.output_rate.tick()
        self.diag.latency.add(time.monotonic() - received)
        if self.skip_rate.rate() > 0:
            self.diag.set_status(
                DiagnosticStatus.WARN, "inference is slower than the input: skipping grids"
            )
        else:
            self.diag.set_status(
                DiagnosticStatus.OK, f"predicting with {self.predictor.name} on {self.device}"
            )

    # -- the work --

    def process(self, msg: OccupancyGrid) -> tuple[np.ndarray, np.ndarray, GridGeometry]:
        """(predicted wire, free confidence, geometry) of one grid; InputRejected if refused."""
        check_grid_cells(msg, self.max_grid_cells)
        observed, geometry = grid_from_msg(msg)
        if msg.header.frame_id != self.frame_id and not geometry.matches(self.mapper_geometry):
            raise InputRejected(
                "frame_geometry",
                f"grid in frame '{msg.header.frame_id}' (not '{self.frame_id}') has "
                f"{describe(geometry)}; "
                "grids in other frames must have the mapper's geometry, "
                f"{describe(self.mapper_geometry)}",
            )
        counts = decode_counts(observed)
        resampler = None
        if not geometry.matches(self.model_geometry):
            if not self.resample_mismatched:
                raise InputRejected(
                    "geometry_mismatch",
                    f"grid has {describe(geometry)} but the model was trained on "
                    f"{describe(self.model_geometry)} "
                    "(set resample_mismatched:=true to resample)",
                )
            resampler = self._resampler(geometry)
            counts = resampler.to_model(counts)
            self.resampled += 1
        started = time.perf_counter()
        prediction = self.predictor.predict(counts)
        self.inference.add(time.perf_counter() - started)
        wire, confidence = model_wire(
            prediction.classes, prediction.p_free, prediction.p_occupied, self.mapping, counts
        )
        if resampler is not None:
            wire, confidence = resampler.to_source(wire), resampler.to_source(confidence)
        predicted, free_confidence = complete(observed, wire, confidence, self.mapping)
        return predicted, free_confidence, geometry

    def _resampler(self, geometry: GridGeometry) -> GridResampler:
        """The cached resampler of a geometry. Built at most ``resample.max_rebuilds_per_s`` times
        a second and kept within ``resample.cache_max_bytes``: a publisher whose geometry changes
        with every grid must neither cost a rebuild per grid nor grow the cache."""

        def build() -> GridResampler:
            # at most one line per 5 s, however many geometries come
            self.get_logger().info(
                f"resampling grids of {describe(geometry)} to the model's "
                f"{describe(self.model_geometry)} and back",
                throttle_duration_sec=5.0,
            )
            return GridResampler(geometry, self.model_geometry)

        return self._resamplers.get(geometry, build)


def main(args=None) -> int:
    return run_node(PredictorNode, args)


if __name__ == "__main__":
    raise SystemExit(main())

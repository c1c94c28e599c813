"""What ``proxmap bag-eval`` runs besides its report: the chain in a process of its own, and the
batched scoring of every method under both protocols."""

from __future__ import annotations

import sys
import time
from pathlib import Path

__all__ = ["Chain", "model_names", "score", "recorded_grids"]


class Chain:
    """``proxmap demo`` on the scored part of the bag, in a process of its own, so that the
    motion truth and the offline scoring use the second core meanwhile (one interpreter would
    serialise them on its lock), and its rclpy context never meets this process's."""

    def __init__(self, argv: list[str], log: Path) -> None:
        import subprocess

        self.log = log
        self._file = open(log, "w")
        self.started = time.monotonic()
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "proxmap_ros.cli.main", *argv],
            stdout=self._file,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
        )
        self.seconds = 0.0

    def wait(self) -> int:
        rc = self.proc.wait()
        self.seconds = time.monotonic() - self.started
        self._file.close()
        return rc

    def stop(self) -> None:
        """End the chain if it still runs (an error or Ctrl-C here): SIGINT, as the user would."""
        import signal
        import subprocess

        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._file.close()


def model_names(models: list[Path]) -> list[str]:
    """Each model by its file name; by its path where two share a name."""
    names = [m.name for m in models]
    out = []
    for m, n in zip(models, names):
        label = n if names.count(n) == 1 else str(m)
        while label in out:
            label += "'"
        out.append(label)
    return out


def score(pairs, frames: list[int], methods: dict, n_sheet: int, desc: str):
    """Both protocols' accumulators of each method over ``frames``, in batches of 16 (the same
    grouping wherever a method is scored, so its sums add up in the same order), the seconds
    each method took and the ``n_sheet`` frames of the sheet. ``methods[name](in_cls, counts,
    ks)`` gives the classes a method publishes for the input counts of frames ``ks``."""
    import numpy as np
    from tqdm import tqdm

    from ..core import grid as g
    from ..learning import metrics as M

    acc = {n: M.ProtocolAccumulator() for n in methods}
    seconds = {n: 0.0 for n in methods}
    picks = (
        set(np.linspace(0, len(frames) - 1, min(n_sheet, len(frames))).round().astype(int))
        if frames
        else set()
    )
    sheet: dict[int, dict] = {}
    batch = 16
    with tqdm(total=len(frames), desc=desc, unit="frame") as bar:
        for b0 in range(0, len(frames), batch):
            ks = frames[b0 : b0 + batch]
            counts = pairs.inputs[ks]
            in_cls = g.counts_to_class(counts)
            tg_cls = g.counts_to_class(pairs.truth.targets[ks])
            preds = {}
            for name, method in methods.items():
                t1 = time.perf_counter()
                preds[name] = method(in_cls, counts, ks)
                seconds[name] += time.perf_counter() - t1
                acc[name].add(in_cls, tg_cls, preds[name])
            for j, k in enumerate(ks):
                if b0 + j in picks:
                    sheet[k] = {
                        "input": in_cls[j],
                        "target": tg_cls[j],
                        **{n: v[j] for n, v in preds.items()},
                    }
            bar.update(len(ks))
    return acc, seconds, sheet


def recorded_grids(bag: Path, topics: list[str], ns: str = "") -> dict[str, dict[int, object]]:
    """The OccupancyGrid messages of ``topics`` (namespace ``ns`` removed) in a recorded bag, by
    header stamp: only those, so that a free-confidence grid per frame is not decoded for
    nothing."""
    from ..bag.codec import deserialize
    from ..bag.io import BagReader

    grids: dict[str, dict[int, object]] = {t: {} for t in topics}
    with BagReader(bag) as reader:
        present = [ns + t for t in topics if ns + t in reader.topics]
        for m in reader.messages(present):
            msg = deserialize(m.data, m.msgtype)
            stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
            grids[m.topic[len(ns) :]][stamp] = msg
    return grids

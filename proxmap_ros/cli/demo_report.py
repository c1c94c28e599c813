"""What ``proxmap demo`` reports once the chain has run: ``summary.json`` (what went in, what
came out, how fast, what was dropped, skipped or lost on the way), its text form
``summary.txt``, and ``sheet.png``, a few frames of every grid output in the paper's colours.

All of it is read from the run's result, the nodes' diagnostics and the recorded bag, so the
report says what happened, not what was meant to.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any, Sequence

if TYPE_CHECKING:
    from rclpy.node import Node

    from ..bag.replay import ReplayResult
    from ..nodes.composition import Stage

# the mapper's input monitor of each input
SENSOR_TYPES_IN = {"scan": "scan", "depth": "depth_image"}


def percentiles_ms(values: Sequence[float]) -> dict[str, float]:
    import numpy as np

    if not values:
        return {}
    p50, p95 = np.percentile(np.asarray(values) * 1e3, [50, 95])
    return {"p50_ms": round(float(p50), 2), "p95_ms": round(float(p95), 2), "n": len(values)}


def node_figures(node: Node) -> dict[str, str]:
    """A node's /diagnostics key/values as they stand (none for a node without ``diag``)."""
    diag = getattr(node, "diag", None)
    if diag is None:
        return {}
    return {kv.key: kv.value for kv in diag.status().values}


def read_outputs(bag: Path, ns: str = "") -> tuple[dict[str, dict[int, Any]], list[float]]:
    """Recorded grids by topic (namespace removed) and stamp, and the speed scales, from the output
    bag."""
    from ..bag.codec import deserialize
    from ..bag.io import BagReader

    grids: dict[str, dict[int, Any]] = {}
    scales: list[float] = []
    with BagReader(bag) as reader:
        for m in reader.messages():
            topic = m.topic[len(ns) :]
            if m.msgtype == "nav_msgs/msg/OccupancyGrid":
                msg = deserialize(m.data, m.msgtype)
                stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
                grids.setdefault(topic, {})[stamp] = msg
            elif topic == "/proxmap/speed_scale":
                scales.append(float(deserialize(m.data, m.msgtype).data))
    return grids, scales


def sheet(grids: dict[str, dict[int, Any]], frames: int, path: Path, footer: str) -> Path | None:
    """``frames`` frames, evenly spread, of every grid output: one row per output."""
    from .. import viz
    from ..ros.grid_msgs import grid_from_msg

    observed = grids.get("/proxmap/observed", {})
    if not observed:
        return None
    stamps = sorted(observed)
    picks = [
        stamps[round(k * (len(stamps) - 1) / max(1, frames - 1))]
        for k in range(min(frames, len(stamps)))
    ]
    columns = [
        ("/proxmap/observed", "observed", viz.wire_rgb),
        ("/proxmap/predicted", "predicted", viz.wire_rgb),
        ("/proxmap/free_confidence", "free confidence", viz.confidence_rgb),
    ]
    columns = [c for c in columns if grids.get(c[0])]
    # one row per output, one column per frame: wide sheets read like a film strip
    rows = []
    for topic, _, draw in columns:
        row = []
        for stamp in picks:
            msg = grids[topic].get(stamp)
            row.append(draw(grid_from_msg(msg)[0]) if msg is not None else None)
        rows.append(row)
    titles = [f"t = {(stamp - stamps[0]) / 1e9:.1f} s" for stamp in picks]
    return viz.save_sheet(
        rows, path, titles=titles, row_labels=[c[1] for c in columns], footer=footer
    )


def summarise(
    *,
    bag: Path,
    input_kind: str,
    rate: float,
    out: Path,
    ns: str,
    chain: list[str],
    skipped: list[tuple[Stage, str]],
    frames_in: int,
    sensor_topic: str,
    mount: str,
    result: ReplayResult,
    figures: dict[str, dict[str, str]],
    stage_outputs: dict[str, tuple[str, ...]],
    scales: list[float],
) -> dict[str, Any]:
    """``summary.json`` of a run (topics without the namespace ``ns``)."""
    summary: dict[str, Any] = {
        "bag": str(bag),
        "input": input_kind,
        "rate": rate,
        "out": str(out),
        "chain": chain,
        "left_out": {s.name: r for s, r in skipped},
        "frames_in": frames_in,
        "sensor_topic": sensor_topic,
        "mount": mount,
        "not_published": result.left_out,
        "namespace": ns or "/",
        "outputs": {t[len(ns) :]: n for t, n in sorted(result.recorded.items())},
        "latency_from_sensor": {
            t[len(ns) :]: percentiles_ms(v) for t, v in sorted(result.latencies_s.items())
        },
        "unanswered_frames": result.expected_missing(),
        "dropped_by_mapper": {
            k: int(v)
            for k, v in figures.get("occupancy_mapper", {}).items()
            if k.startswith("dropped")
        },
        "skipped_by_predictor": int(figures["predictor"]["skipped_grids"])
        if "predictor" in figures
        else None,
        "mapper_processing_ms": {
            k: float(v)
            for k, v in figures.get("occupancy_mapper", {}).items()
            if k.startswith("processing_")
        },
        "speed_scale": (
            {
                "min": min(scales),
                "mean": sum(scales) / len(scales),
                "max": max(scales),
                "n": len(scales),
            }
            if scales
            else None
        ),
        "delivery": delivery(
            figures,
            stage_outputs,
            {t[len(ns) :]: n for t, n in result.recorded.items()},
            frames_in,
            SENSOR_TYPES_IN.get(input_kind),
        ),
        "ended": result.settled,
        "wall_s": round(result.wall_s, 2),
    }
    if "predictor" in figures:
        summary["predictor_inference_ms"] = {
            k: figures["predictor"].get(k) for k in ("inference_p50_ms", "inference_p95_ms")
        }
        summary["model"] = figures["predictor"].get("model")
    return summary


def delivery(
    figures: dict[str, dict[str, str]],
    outputs: dict[str, tuple[str, ...]],
    recorded: dict[str, int],
    frames_in: int,
    mapper_topic: str | None,
) -> dict[str, Any]:
    """What each node published against what the recorder got, and what the mapper received of
    the frames the replay published: loss that no queue reports, which a fast replay would
    otherwise hide."""
    topics: dict[str, dict[str, int]] = {}
    for name, names in outputs.items():
        published = figures.get(name, {}).get("messages_out")
        for topic in names:
            if published is not None and topic in recorded:
                topics[topic] = {
                    "published": int(published),
                    "recorded": int(recorded[topic]),
                    "missing": max(0, int(published) - int(recorded[topic])),
                }
    mapper = figures.get("occupancy_mapper", {})
    received = mapper.get("messages_in")
    return {
        "topics": topics,
        "sensor_frames": {
            "published": frames_in,
            "received_by_mapper": int(received) if received else None,
            "lost_by_stamps": int(mapper.get(f"topic.{mapper_topic}.lost", 0)),
        },
        "missing_total": (
            sum(t["missing"] for t in topics.values())
            + (max(0, frames_in - int(received)) if received is not None else 0)
        ),
    }


def format_summary(s: dict[str, Any]) -> str:
    lines = [
        f"proxmap demo: {s['bag']} ({s['input']}, rate {s['rate']:g}) -> {s['out']}",
        f"chain:   replay -> {' -> '.join(s['chain'])}",
    ]
    for name, reason in s["left_out"].items():
        lines.append(f"         left out {name}: {reason}")
    lines.append(f"in:      {s['frames_in']} frames on {s['sensor_topic']}")
    lines.append("out:     " + ", ".join(f"{t} {n}" for t, n in s["outputs"].items()))
    for topic, p in s["latency_from_sensor"].items():
        if p:
            lines.append(
                f"latency: sensor -> {topic}: p50 {p['p50_ms']:.1f} ms, p95 {p['p95_ms']:.1f} ms"
            )
    if s["mapper_processing_ms"]:
        m = s["mapper_processing_ms"]
        lines.append(
            f"mapper:  processing p50 {m.get('processing_p50_ms', float('nan')):.2f} ms, "
            f"p95 {m.get('processing_p95_ms', float('nan')):.2f} ms"
        )
    if s.get("predictor_inference_ms"):
        p = s["predictor_inference_ms"]
        lines.append(
            f"model:   {s.get('model')} inference p50 {p['inference_p50_ms']} ms, "
            f"p95 {p['inference_p95_ms']} ms"
        )
    dropped = s["dropped_by_mapper"]
    reasons = ", ".join(f"{k.split('.', 1)[1]} {v}" for k, v in dropped.items() if "." in k)
    lines.append(
        f"dropped: {dropped.get('dropped_total', 0)} by occupancy_mapper"
        + (f" ({reasons})" if reasons else "")
    )
    if s["skipped_by_predictor"] is not None:
        lines.append(f"skipped: {s['skipped_by_predictor']} grids by predictor")
    lines.append(f"unanswered: {s['unanswered_frames']} of {s['frames_in']} frames")
    d = s.get("delivery")
    if d:
        frames = d["sensor_frames"]
        parts = [
            f"{t} {v['recorded']} of {v['published']}"
            + (f" ({v['missing']} lost)" if v["missing"] else "")
            for t, v in d["topics"].items()
        ]
        if frames["received_by_mapper"] is not None:
            lost = frames["published"] - frames["received_by_mapper"]
            parts.insert(
                0,
                f"mapper got {frames['received_by_mapper']} of {frames['published']} frames"
                + (f" ({lost} lost)" if lost > 0 else ""),
            )
        lines.append("recorded: " + ", ".join(parts))
    if s["speed_scale"]:
        v = s["speed_scale"]
        lines.append(
            f"speed:   scale min {v['min']:.2f}, mean {v['mean']:.2f}, max {v['max']:.2f} "
            f"(n={v['n']})"
        )
    lines.append(f"ended:   {s['ended']} after {s['wall_s']:.1f} s")
    return "\n".join(lines)

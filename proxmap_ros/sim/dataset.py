"""Simulator datasets: rooms x yaw steps fanned out to worker processes, written as shards.

A dataset directory is complete when its manifest exists (``data.shards`` writes it last), and
it is written under a temporary name and renamed into place, so a trainer never sees half a
dataset, and a dataset being replaced stays readable until the new one is ready.

The manifest records the generator version, domain, split, rooms and every collection
parameter; ``regenerate`` rebuilds the identical arrays from it. Units of work are ordered
(room, yaw) and their pairs written in that order whatever the number of workers, so the
shards do not depend on it either.
"""

from __future__ import annotations

import dataclasses
import multiprocessing
import os
import shutil
import time
from pathlib import Path
from typing import Any

import numpy as np

from .. import __version__
from ..core.grid import PROXIMAL_GRID
from ..data.shards import MANIFEST, DatasetError, ShardWriter, read_manifest
from .collect import CollectionParams, collect_room_yaw
from .nearfield import NearFieldTally
from .world import SUPPORTED_VERSIONS, make_world, split_rooms

GENERATOR = "proxmap_ros.sim"
SHARD_SIZE = 500


def _work(task):
    domain, room_id, yaw_index, params_dict = task
    return collect_room_yaw(domain, room_id, yaw_index, CollectionParams.from_dict(params_dict))


def build_manifest(domain: str, split: str, params: CollectionParams, rooms) -> dict[str, Any]:
    return {
        "generator": GENERATOR,
        "generator_version": params.world_version,
        "package_version": __version__,
        "domain": domain,
        "split": split,
        "sensor": params.sensor,
        "rooms": list(rooms),
        "params": params.to_dict(),
        "geometry": {
            "size": PROXIMAL_GRID.size,
            "resolution": PROXIMAL_GRID.resolution,
            "origin_x": PROXIMAL_GRID.origin_x,
            "origin_y": PROXIMAL_GRID.origin_y,
        },
        "arrays": {
            "inputs": "(N, H, W) int8 counts of the input view (Cam_Center, or Wei's lower "
            "camera)",
            "targets": "(N, H, W) int8 counts, core.grid.fuse_views of all views (the paper's "
            "three and the usable path views)",
            "room_id": "(N,) int32",
            "pose": "(N, 3) float32 world x, y (m), yaw (rad)",
            "pose_index": "(N,) int32 position * yaw steps + yaw step, within the room",
            "occupied_fraction": "(N,) float32 of the paper's three-view target, on "
            "params.occupied_basis (the filter's figure)",
            "views": "(N, V, H, W) int8 the other views' counts (only with keep_views): the side "
            "views, then one per params.path_views (all zero where that view was not usable)",
            "path_views": "(N, P) bool which of params.path_views each target fuses (only with "
            "path views)",
        },
        "world_digests": {
            str(r): make_world(domain, r, params.seed, params.world_version).digest()
            for r in rooms
        },
    }


def generate(
    out_dir,
    domain: str,
    split: str,
    params: CollectionParams,
    workers: int = 2,
    progress: bool = True,
    overwrite: bool = False,
    rooms=None,
) -> dict[str, Any]:
    """Generate a dataset into ``out_dir``; returns the manifest (with its ``stats``).

    ``rooms`` overrides the split's room list (tests, quick looks); the manifest records it.
    """
    out_dir = Path(out_dir)
    if (out_dir / MANIFEST).exists() and not overwrite:
        raise DatasetError(f"{out_dir} already holds a dataset (pass --overwrite to replace it)")
    rooms = tuple(split_rooms(domain, split) if rooms is None else rooms)
    manifest = build_manifest(domain, split, params, rooms)
    n_yaw = int(round(360.0 / params.yaw_step_deg))
    tasks = [(domain, r, k, params.to_dict()) for r in rooms for k in range(n_yaw)]

    tmp = out_dir.with_name(f".{out_dir.name}.tmp-{os.getpid()}")
    if tmp.exists():
        shutil.rmtree(tmp)
    stats = {"poses": 0, "sides_blocked": 0, "too_occupied": 0, "rejected": 0, "kept": 0}
    per_room: dict[str, int] = {str(r): 0 for r in rooms}
    near_field = NearFieldTally()
    start = time.monotonic()
    writer = ShardWriter(tmp, manifest, shard_size=SHARD_SIZE)
    bar = _progress(len(tasks), f"{domain}/{split}/{params.sensor}", progress)
    try:
        for result in _run(tasks, workers):
            for key in stats:
                stats[key] += result["stats"][key]
            near_field.merge(result["near_field"])
            arrays = result["arrays"]
            if arrays is not None:
                per_room[str(result["room_id"])] += len(arrays["inputs"])
                for n in range(len(arrays["inputs"])):
                    writer.add(
                        arrays["inputs"][n],
                        arrays["targets"][n],
                        **{k: v[n] for k, v in arrays.items() if k not in ("inputs", "targets")},
                    )
            if bar is not None:
                bar.update(1)
                bar.set_postfix(pairs=stats["kept"])
        if stats["kept"] == 0:
            raise DatasetError(f"no pairs survived for {domain}/{split} (poses {stats['poses']})")
        considered = max(stats["poses"] - stats["sides_blocked"] - stats["rejected"], 1)
        writer.manifest["stats"] = dict(
            stats,
            pairs_per_room=per_room,
            dropped_occupied_fraction=stats["too_occupied"] / considered,
            seconds=round(time.monotonic() - start, 1),
            workers=workers,
            near_field=near_field.summary(),
        )
        writer.close()
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    finally:
        if bar is not None:
            bar.close()
    _swap_into_place(tmp, out_dir)
    return read_manifest(out_dir)


def _swap_into_place(tmp: Path, out_dir: Path) -> None:
    """Rename the finished dataset over the old one: a reader holding the old files keeps them."""
    old = None
    if out_dir.exists():
        old = out_dir.with_name(f".{out_dir.name}.old-{os.getpid()}")
        out_dir.rename(old)
    tmp.rename(out_dir)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def _run(tasks, workers: int):
    if workers <= 1:
        for t in tasks:
            yield _work(t)
        return
    # fork shares the imported modules; results come back in task order (imap)
    # workers leave stop signals to the parent (shutdown.worker_init): a signal to the process
    # group must unwind the parent once, not print a traceback per worker or hang the pool
    from ..shutdown import worker_init

    ctx = multiprocessing.get_context("fork")
    with ctx.Pool(workers, initializer=worker_init) as pool:
        yield from pool.imap(_work, tasks, chunksize=1)


def _progress(total: int, desc: str, enabled: bool):
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="room-yaw", dynamic_ncols=True)


def regenerate(
    manifest_source, out_dir, workers: int = 2, progress: bool = True, overwrite: bool = False
) -> dict[str, Any]:
    """Rebuild a dataset from its manifest (a dataset directory or a manifest.json path)."""
    source = Path(manifest_source)
    directory = source.parent if source.is_file() else source
    manifest = read_manifest(directory)
    if manifest.get("generator") != GENERATOR:
        raise DatasetError(
            f"{directory} was not made by the simulator (generator {manifest.get('generator')!r})"
        )
    version = manifest.get("generator_version")
    if version not in SUPPORTED_VERSIONS:
        raise DatasetError(
            f"{directory} was made by simulator version {version}, this build makes "
            f"{', '.join(map(str, SUPPORTED_VERSIONS))}: the worlds differ, it cannot be rebuilt"
        )
    try:
        params = CollectionParams.from_dict(manifest["params"])
    except (KeyError, TypeError, ValueError) as err:
        raise DatasetError(f"{directory}: bad parameters in the manifest: {err}") from err
    if params.world_version != version:  # an old manifest's params lack it: from_dict said 1
        params = dataclasses.replace(params, world_version=version)
    return generate(
        out_dir,
        manifest["domain"],
        manifest["split"],
        params,
        workers,
        progress,
        overwrite,
        rooms=manifest["rooms"],
    )


def dataset_digest(directory) -> str:
    """Hash of every array of a dataset (the content, independent of compression)."""
    import hashlib

    from ..data.shards import iter_shards

    h = hashlib.sha256()
    for shard in iter_shards(directory):
        for key in sorted(shard):
            h.update(key.encode())
            h.update(np.ascontiguousarray(shard[key]).tobytes())
    return h.hexdigest()[:16]

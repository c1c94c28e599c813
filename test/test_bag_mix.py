"""Leave-buildings-out bag datasets (``--whole``) and training on a mix of the simulator's pairs
and real drives' motion truth (``learning.pairs.load_mix``, ``proxmap train --mix``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import REPO
from learning_data import write_rooms
from test_real_bags import scan_slice

from proxmap_ros.bag.dataset import GENERATOR, SplitSettings, split_whole
from proxmap_ros.bag.visibility import pack
from proxmap_ros.data.shards import ShardWriter, read_manifest
from proxmap_ros.learning.pairs import load_mix, mix_order, mix_shares

SIM_SCAN_BAG = REPO / "bags" / "sim_living_scan"


def test_a_whole_bag_goes_into_one_split_test_keeps_every_frame_train_is_thinned():
    poses = np.zeros((30, 3))
    poses[:, 0] = np.arange(30) * 0.1  # 0.1 m apart: thinning to 0.2 m keeps every other
    usable = np.ones(30, bool)
    usable[5] = False
    split = SplitSettings(spacing_m=0.2)
    test = split_whole(poses, usable, split, "test")
    assert list(test["test"]) == [k for k in range(30) if k != 5]
    assert len(test["train"]) == len(test["val"]) == len(test["excluded"]) == 0
    train = split_whole(poses, usable, split, "train")
    assert len(train["test"]) == len(train["val"]) == 0
    assert 10 <= len(train["train"]) <= 16 and 5 not in train["train"]
    assert len(train["train"]) + len(train["thinned"]) == 29
    val = split_whole(poses, usable, split, "val")
    assert list(val["val"]) == list(train["train"]) and len(val["train"]) == 0
    with pytest.raises(ValueError, match="one of train, val, test"):
        split_whole(poses, usable, split, "holdout")


def test_whole_names_bags_by_directory_and_refuses_unknown_names_and_two_splits():
    from proxmap_ros.cli import CliError
    from proxmap_ros.cli.bag_dataset import whole_assignment

    bags = [Path("data/intel"), Path("/x/radish/aces"), Path("/x/radish/fhw")]
    assert whole_assignment([], bags) == [None, None, None]
    assert whole_assignment(["val=aces", "test=/x/radish/fhw"], bags) == [None, "val", "test"]
    assert whole_assignment(["test"], bags) == ["test"] * 3
    with pytest.raises(CliError, match="no bag named 'orebro'"):
        whole_assignment(["test=orebro"], bags)
    with pytest.raises(CliError, match="both val and test"):
        whole_assignment(["val=aces", "test=aces,fhw"], bags)
    with pytest.raises(CliError, match="must be one of"):
        whole_assignment(["holdout=aces"], bags)


def test_bag_dataset_keeps_a_whole_bag_in_one_split_and_lists_bags_by_hash(tmp_path):
    from proxmap_ros.bag.dataset import write_bag_dataset
    from proxmap_ros.bag.selfsup import bag_digest

    building_a = scan_slice(SIM_SCAN_BAG, tmp_path / "a", 14)  # split by time
    building_b = scan_slice(SIM_SCAN_BAG, tmp_path / "b", 10)  # held out whole
    summary = write_bag_dataset(
        [building_a, building_b],
        tmp_path / "ds",
        split=SplitSettings(exclusion_m=0.0, spacing_m=0.0, turn=0.0),
        whole=[None, "test"],
    )
    sha_a, sha_b = bag_digest(building_a), bag_digest(building_b)
    assert sha_a != sha_b
    a, b = summary["bags"]
    assert a["assignment"] == "time" and b["assignment"] == "test"
    assert b["pairs"]["test"] == b["usable"] > 0 and b["pairs"]["train"] == b["pairs"]["val"] == 0
    assert a["pairs"]["train"] > 0 and a["pairs"]["test"] > 0
    for split in ("train", "val", "test"):
        manifest = read_manifest(tmp_path / "ds" / split)
        assert manifest["split_bags"] == summary["split_bags"] and manifest["version"] == 3
    assert summary["split_bags"]["train"] == [sha_a]
    assert summary["split_bags"]["test"] == [sha_a, sha_b]
    test = read_manifest(tmp_path / "ds" / "test")
    assert test["num_pairs"] == a["pairs"]["test"] + b["pairs"]["test"]
    with pytest.raises(ValueError, match="2 whole-bag splits for 1 bags"):
        write_bag_dataset([building_a], tmp_path / "bad", whole=[None, "test"])


def _bag_source(directory: Path, pairs: int, size: int = 64, seen_masks: bool = True) -> Path:
    """A stand-in for a ``proxmap bag-dataset`` train split: tiny rooms, the bag generator's
    manifest naming one bag by sha256, and (``seen_masks``) a seen mask per pair."""
    rooms = write_rooms(directory.parent / f"{directory.name}_rooms", pairs, seed=7, size=size)
    manifest = read_manifest(rooms)
    manifest.pop("shards")
    manifest.update(
        generator=GENERATOR,
        version=3,
        split="train",
        input_fov=1.5708,
        bags=[{"path": "radish/aces", "sha256": "ab" * 32, "assignment": "train"}],
    )
    if seen_masks:
        manifest["seen_mask"] = "packbits(axis=-1)"
    from proxmap_ros.data.shards import load_dataset

    data = load_dataset(rooms)
    with ShardWriter(directory, manifest) as w:
        for x, y in zip(data["inputs"], data["targets"]):
            extra = {"seen": pack(np.ones((size, size), bool))} if seen_masks else {}
            w.add(x, y, **extra)
    return directory


def test_the_mix_samples_each_source_by_its_share_and_walks_through_all_its_pairs():
    sizes, shares = (10, 30), mix_shares((10, 30), (3.0, 1.0))
    assert shares == (0.75, 0.25)
    seen_first: list[int] = []
    for epoch in (1, 2):
        order = mix_order(sizes, shares, epoch, seed=0)
        assert len(order) == 40
        from_first = order[order < 10]
        assert len(from_first) == 30 and len(order) - len(from_first) == 10
        seen_first += list(from_first)
    # 30 draws an epoch from 10 pairs: every pair three times per epoch, none more often
    assert np.bincount(seen_first, minlength=10).tolist() == [6] * 10
    # the second source (30 pairs, 10 draws an epoch) shows each pair once in three epochs
    second = np.concatenate([mix_order(sizes, shares, e, 0) for e in (1, 2, 3)])
    assert sorted(second[second >= 10].tolist()) == list(range(10, 40))
    # a source with weight 0 is never drawn; proportional weights are a plain permutation
    assert (mix_order(sizes, mix_shares(sizes, (1.0, 0.0)), 1, 0) < 10).all()
    assert sorted(mix_order(sizes, mix_shares(sizes, None), 1, 0).tolist()) == list(range(40))
    with pytest.raises(ValueError, match="positive sum"):
        mix_shares(sizes, (0.0, 0.0))


def test_a_mix_of_simulator_and_bag_pairs_agrees_on_seen_masks(tmp_path):
    sim = write_rooms(tmp_path / "sim", 6, seed=1)
    bags = _bag_source(tmp_path / "bags", 4)
    old = _bag_source(tmp_path / "old", 3, seen_masks=False)
    mix = load_mix([sim, bags, old], (1.0, 1.0, 2.0))
    assert mix.sizes == (6, 4, 3) and mix.shares == (0.25, 0.25, 0.5)
    assert mix.seen is not None and mix.seen.shape == (13, 64, 8)
    # the simulator's unknown cells were seen by nobody; an old bag set's are undecided
    assert (mix.seen[:6] == 0).all() and (mix.seen[6:] == 255).all()
    kinds = [s["kind"] for s in mix.summary["sources"]]
    assert kinds == ["simulator", "bags", "bags"]
    assert mix.summary["sources"][1]["bags"][0]["sha256"] == "ab" * 32
    # the simulator alone keeps its set as it was (no masks, one source)
    alone = load_mix([sim])
    assert (
        alone.seen is None and alone.sizes == (6,) and alone.summary["generator"] == "test rooms"
    )


def test_train_on_a_mix_draws_both_sources_and_records_the_mix_in_the_model_file(
    tmp_path, monkeypatch
):
    import proxmap_ros.learning.training as T
    from proxmap_ros.cli.train import default_unknown_target_weight
    from proxmap_ros.learning.checkpoint import read_checkpoint
    from proxmap_ros.learning.losses import class_frequencies

    sim = write_rooms(tmp_path / "sim", 12, seed=1)
    bags = _bag_source(tmp_path / "bags", 12)
    val = write_rooms(tmp_path / "val", 4, seed=2)
    assert default_unknown_target_weight([sim, bags], "proxmap") == 1.0
    drawn: list[np.ndarray] = []
    make_batch = T.make_batch

    def recording(inputs, targets, idx, *args, **kwargs):
        if len(inputs) == 24:  # the training pairs, not the validation ones
            drawn.append(np.asarray(idx))
        return make_batch(inputs, targets, idx, *args, **kwargs)

    monkeypatch.setattr(T, "make_batch", recording)
    settings = T.TrainSettings(
        epochs=1,
        width=4,
        pool=1,
        batch=4,
        threads=1,
        progress=False,
        mix=(1.0, 3.0),
        class_weight_power=1.0,
    )
    result = T.train(settings, [sim, bags], [val], tmp_path / "run")
    assert result["seen_masks"]
    idx = np.concatenate(drawn)
    assert len(idx) == 24  # an epoch: as many draws as pairs
    assert (idx < 12).sum() == 6 and (idx >= 12).sum() == 18  # 1 : 3
    config = read_checkpoint(result["best_path"])["config"]
    training = config["training"]
    assert training["mix"]["shares"] == [0.25, 0.75] and training["mix"]["weights"] == [1.0, 3.0]
    sources = training["data"]["sources"]
    assert [s["path"] for s in sources] == [str(sim), str(bags)]
    assert [s["kind"] for s in sources] == ["simulator", "bags"]
    assert sources[1]["bags"] == [
        {"path": "radish/aces", "sha256": "ab" * 32, "assignment": "train", "pairs": None}
    ]
    assert training["data"]["pairs"] == 24 and training["data"]["seen_mask"]
    from proxmap_ros.learning.cards import mix_lines

    card = "\n".join(mix_lines(training))  # what the model card says went in
    assert f"`radish/aces` sha256 `{'ab' * 32}` (whole)" in card and "75% of the draws" in card
    # the class weights balance the mix as drawn (1 : 3), not the pairs as stored (1 : 1)
    from proxmap_ros.data.shards import load_dataset

    f_sim = np.asarray(class_frequencies(load_dataset(sim)["targets"]))
    f_bag = np.asarray(class_frequencies(load_dataset(bags)["targets"]))
    assert training["loss"]["class_frequencies"] == pytest.approx(
        (0.25 * f_sim + 0.75 * f_bag).tolist(), abs=1e-5
    )
    # resuming with another mix is refused: the run would silently change what it learns from
    settings.mix, settings.epochs = (1.0, 1.0), 2
    with pytest.raises(T.CheckpointError, match="mix"):
        T.train(settings, [sim, bags], [val], tmp_path / "run", resume=True)

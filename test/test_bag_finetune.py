"""Fine-tuning on motion ground truth: cells the truth does not know leave the loss
(``LossSpec.unknown_target_weight``), the choice is recorded in the checkpoint and comes back, and
``proxmap train`` sets it by itself on a bag dataset."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from learning_data import write_rooms

from proxmap_ros.core import grid as g
from proxmap_ros.learning.checkpoint import read_checkpoint
from proxmap_ros.learning.losses import LossSpec, reconstruction_loss
from proxmap_ros.learning.training import TrainSettings, train


def test_cells_the_target_does_not_know_leave_the_loss_or_count_their_weight():
    target = torch.tensor([[[g.FREE, g.UNKNOWN, g.OCCUPIED]]])
    logits = torch.randn(1, 3, 1, 3, generator=torch.Generator().manual_seed(0))
    per = -torch.log_softmax(logits, 1)[0, :, 0, :]
    l_free, l_unk, l_occ = (
        per[g.FREE, 0].item(),
        per[g.UNKNOWN, 1].item(),
        per[g.OCCUPIED, 2].item(),
    )
    known_only = LossSpec(unknown_target_weight=0.0)
    assert not known_only.plain
    got = reconstruction_loss(logits, target, "ce", "classification", known_only).item()
    assert got == pytest.approx((l_free + l_occ) / 2)
    # whatever the model says about the unknown cell, the loss does not move
    logits2 = logits.clone()
    logits2[0, :, 0, 1] = torch.tensor([5.0, -5.0, 3.0])
    assert reconstruction_loss(
        logits2, target, "ce", "classification", known_only
    ).item() == pytest.approx(got)
    half = LossSpec(unknown_target_weight=0.5, class_weights=(1.0, 1.0, 3.0))
    got = reconstruction_loss(logits, target, "ce", "classification", half).item()
    assert got == pytest.approx((l_free + 0.5 * l_unk + 3 * l_occ) / 4.5)


def test_the_target_unknown_weight_round_trips_through_the_checkpoint(tmp_path):
    tr = write_rooms(tmp_path / "train", 16, seed=1)
    va = write_rooms(tmp_path / "val", 8, seed=2)
    settings = TrainSettings(
        epochs=1, width=4, pool=1, batch=8, threads=1, progress=False, unknown_target_weight=0.0
    )
    config = read_checkpoint(train(settings, tr, va, tmp_path / "run")["best_path"])["config"]
    spec = LossSpec.from_config(config["training"]["loss"])
    assert spec.unknown_target_weight == 0.0 and spec.class_weights == (1.0, 1.0, 1.0)
    assert LossSpec.from_config(spec.to_config()) == spec
    # files written before the field existed read as weight 1
    old = dict(spec.to_config())
    old.pop("unknown_target_weight")
    assert LossSpec.from_config(old).unknown_target_weight == 1.0


def test_train_leaves_truth_unknown_cells_out_by_itself_on_a_bag_dataset(tmp_path):
    from proxmap_ros.bag.dataset import GENERATOR
    from proxmap_ros.cli.train import default_unknown_target_weight
    from proxmap_ros.data.shards import ShardWriter

    bag_ds = tmp_path / "bags" / "train"
    with ShardWriter(bag_ds, {"generator": GENERATOR, "split": "train"}) as w:
        w.add(np.zeros((256, 256), np.int8), np.zeros((256, 256), np.int8))
    sim = write_rooms(tmp_path / "sim", 2, seed=3)
    assert default_unknown_target_weight(bag_ds, "proxmap") == 0.0
    assert default_unknown_target_weight(bag_ds, "class-gan") == 0.0
    # regression: no class to leave out
    assert default_unknown_target_weight(bag_ds, "reg-mse") == 1.0
    assert default_unknown_target_weight(sim, "proxmap") == 1.0


def test_a_strict_time_budget_cuts_the_epoch_and_keeps_what_it_trained(tmp_path, monkeypatch):
    import proxmap_ros.learning.training as T
    import proxmap_ros.learning.validation as V

    tr = write_rooms(tmp_path / "train", 64, seed=1)
    va = write_rooms(tmp_path / "val", 8, seed=2)
    batches = []
    make_batch = T.make_batch
    for module in (T, V):  # training's batches and validation's
        monkeypatch.setattr(
            module, "make_batch", lambda *a, **k: (batches.append(1), make_batch(*a, **k))[1]
        )
    for strict in (False, True):
        batches.clear()
        settings = TrainSettings(
            epochs=3,
            width=4,
            pool=1,
            batch=4,
            threads=1,
            progress=False,
            time_budget_s=1e-6,
            strict_budget=strict,
        )
        result = train(settings, tr, va, tmp_path / f"run{strict}")
        assert result["stop_reason"] == "time budget" and len(result["history"]) == 1
        assert np.isfinite(result["history"][0]["val_loss"])
        assert read_checkpoint(result["best_path"])["config"]["training"]["epochs_trained"] == 1
        # 16 training batches of 4 and one validation batch; strict: the first batch, then
        # validation
        assert len(batches) == (2 if strict else 17), (strict, len(batches))

"""Class-balanced training: the class frequencies and weights on hand-made targets, the weighted
and focal losses against hand-computed values, and the weights' round trip through a checkpoint."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from learning_data import write_rooms

from proxmap_ros.core import grid as g
from proxmap_ros.learning.checkpoint import read_checkpoint
from proxmap_ros.learning.losses import (
    LossSpec,
    class_frequencies,
    class_weights,
    reconstruction_loss,
)
from proxmap_ros.learning.training import TrainSettings, train


def test_class_frequencies_count_signs_over_all_cells():
    t = np.zeros((2, 4, 4), np.int8)
    t[0, 0, :] = -3  # 4 free
    t[1, :, 0] = -1  # 4 free
    t[1, 3, 3] = 7  # 1 occupied
    f = class_frequencies(t)
    assert f[g.FREE] == pytest.approx(8 / 32) and f[g.OCCUPIED] == pytest.approx(1 / 32)
    assert f[g.UNKNOWN] == pytest.approx(23 / 32)


def test_class_weights_are_inverse_frequency_to_a_power_with_free_one():
    f = [0.25, 0.70, 0.05]
    assert class_weights(f, 1.0) == pytest.approx((1.0, 0.25 / 0.70, 5.0))
    assert class_weights(f, 0.5) == pytest.approx((1.0, math.sqrt(0.25 / 0.70), math.sqrt(5.0)))
    assert class_weights(f, 0.0) == (1.0, 1.0, 1.0)
    # a class that never occurs gets the largest weight of the others, not infinity
    assert class_weights([0.5, 0.5, 0.0], 1.0) == pytest.approx((1.0, 1.0, 1.0))


def test_weighted_cross_entropy_is_the_weighted_mean_of_cell_losses():
    target = torch.tensor([[[0, 2]]])  # free, occupied
    logits = torch.zeros(1, 3, 1, 2)
    logits[0, 0, 0, 1] = 2.0  # the occupied cell leans free: loss there is larger
    per = -torch.log_softmax(logits, 1)[0, :, 0, :]
    l_free, l_occ = per[0, 0].item(), per[2, 1].item()
    spec = LossSpec(class_weights=(1.0, 1.0, 4.0))
    got = reconstruction_loss(logits, target, "ce", "classification", spec).item()
    assert got == pytest.approx((l_free + 4 * l_occ) / 5)
    assert reconstruction_loss(logits, target, "ce", "classification").item() == pytest.approx(
        (l_free + l_occ) / 2
    )
    # focal: each cell scaled by (1 - p_t)^gamma
    focal = LossSpec(focal_gamma=2.0)
    p_free, p_occ = math.exp(-l_free), math.exp(-l_occ)
    want = ((1 - p_free) ** 2 * l_free + (1 - p_occ) ** 2 * l_occ) / 2
    assert reconstruction_loss(
        logits, target, "ce", "classification", focal
    ).item() == pytest.approx(want)
    # inpaint weighting: input-unknown cells count inpaint_weight times
    inpaint = LossSpec(inpaint_weight=3.0)
    unknown_in = torch.tensor([[[False, True]]])
    got = reconstruction_loss(logits, target, "ce", "classification", inpaint, unknown_in).item()
    assert got == pytest.approx((l_free + 3 * l_occ) / 4)


def test_class_weights_round_trip_through_the_checkpoint(tmp_path):
    tr = write_rooms(tmp_path / "train", 16, seed=1)
    va = write_rooms(tmp_path / "val", 8, seed=2)
    settings = TrainSettings(
        epochs=1,
        width=4,
        pool=1,
        batch=8,
        threads=1,
        progress=False,
        class_weight_power=1.0,
        focal_gamma=1.0,
        inpaint_weight=2.0,
    )
    result = train(settings, tr, va, tmp_path / "run")
    config = read_checkpoint(result["best_path"])["config"]
    spec = LossSpec.from_config(config["training"]["loss"])
    from proxmap_ros.data.shards import load_dataset

    freq = class_frequencies(load_dataset(tr)["targets"])
    assert spec.class_frequencies == pytest.approx(freq, abs=1e-6)
    assert spec.class_weights == pytest.approx(class_weights(freq, 1.0))
    assert spec.class_weights[g.OCCUPIED] > spec.class_weights[g.FREE] == 1.0
    assert (spec.focal_gamma, spec.inpaint_weight, spec.power) == (1.0, 2.0, 1.0)
    assert LossSpec.from_config(spec.to_config()) == spec

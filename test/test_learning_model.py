"""UNet shapes, pre/post-processing against core.grid, checkpoint round trip and its errors,
GridPredictor."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from proxmap_ros.core import grid as g
from proxmap_ros.core.completion import completed_classes
from proxmap_ros.core.errors import InputRejected
from proxmap_ros.learning.checkpoint import (
    CheckpointError,
    load_checkpoint,
    read_checkpoint,
    save_checkpoint,
)
from proxmap_ros.learning.inference import GridPredictor
from proxmap_ros.learning.unet import PatchDiscriminator, UNet, fuse_batchnorm
from proxmap_ros.learning.variants import (
    build_model,
    decode_outputs,
    encode_inputs,
    encode_targets,
    mirror_left_right,
)

SMALL = g.GridGeometry.from_extent(64, 2.5)


@pytest.mark.parametrize("pool", [1, 2])
@pytest.mark.parametrize("size", [64, 70])
def test_unet_keeps_the_grid_size(pool, size):
    net = UNet(3, 3, width=4, pool=pool)
    out = net(torch.zeros(2, 3, size, size))
    assert out.shape == (2, 3, size, size)


def test_unet_has_five_encoder_and_five_decoder_blocks():
    net = UNet(3, 3, width=4)
    assert len(net.downs) == 5 and len(net.ups) == 5
    # deepest scale of a 256 grid is 8x8
    feats = []
    net.downs[-1].register_forward_hook(lambda m, i, o: feats.append(o.shape))
    net(torch.zeros(1, 3, 256, 256))
    assert feats[0][-2:] == (8, 8)


def test_pooled_unet_runs_its_encoder_at_half_resolution():
    net = UNet(1, 1, width=4, pool=2)
    feats = []
    net.stem.register_forward_hook(lambda m, i, o: feats.append(o.shape))
    out = net(torch.zeros(1, 1, 256, 256))
    assert feats[0][-2:] == (128, 128)
    assert out.shape[-2:] == (256, 256)


def test_patch_discriminator_gives_a_grid_of_patch_logits():
    d = PatchDiscriminator(6, width=4)
    out = d(torch.zeros(2, 6, 256, 256))
    assert out.shape[0] == 2 and out.shape[1] == 1 and 20 < out.shape[-1] < 40


def test_fused_batchnorm_gives_the_same_outputs():
    torch.manual_seed(0)
    net = UNet(3, 3, width=4).train()
    x = torch.randn(4, 3, 64, 64)
    net(x)  # move the running statistics away from their initial values
    net.eval()
    with torch.no_grad():
        ref = net(x)
        fused = fuse_batchnorm(net)(x)
    assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in net.modules())
    assert torch.allclose(ref, fused, atol=1e-4)


def test_encoding_follows_core_grid_thresholds():
    counts = np.arange(g.COUNT_MIN, g.COUNT_MAX + 1, dtype=np.int8).reshape(1, 3, 7)
    t = torch.from_numpy(counts)
    onehot = encode_inputs(t, "classification")
    assert onehot.shape == (1, 3, 3, 7)
    np.testing.assert_array_equal(onehot[0].numpy(), g.one_hot(g.counts_to_class(counts[0])))
    probs = encode_inputs(t, "regression")
    np.testing.assert_allclose(probs[0, 0].numpy(), g.counts_to_prob(counts[0]), rtol=1e-6)
    np.testing.assert_array_equal(
        encode_targets(t, "classification")[0].numpy(), g.counts_to_class(counts[0])
    )


def test_decode_regression_uses_the_paper_thresholds():
    p = torch.tensor([0.2, 0.495, 0.5, 0.504, 0.505, 0.9])
    logits = torch.log(p / (1 - p)).reshape(1, 1, 1, 6)
    classes, p_free, p_occ = decode_outputs(logits, "regression")
    assert classes.flatten().tolist() == [
        g.FREE,
        g.FREE,
        g.UNKNOWN,
        g.UNKNOWN,
        g.OCCUPIED,
        g.OCCUPIED,
    ]
    np.testing.assert_allclose(p_occ.flatten().numpy(), p.numpy(), rtol=1e-4)
    np.testing.assert_allclose(p_free.flatten().numpy(), 1 - p.numpy(), rtol=1e-4)


def test_decode_classification_is_argmax():
    logits = torch.tensor([[5.0, 0.0, 0.0], [0.0, 2.0, 1.0], [0.0, 1.0, 3.0]]).T.reshape(
        1, 3, 1, 3
    )
    classes, p_free, p_occ = decode_outputs(logits, "classification")
    assert classes.flatten().tolist() == [g.FREE, g.UNKNOWN, g.OCCUPIED]
    assert p_free[0, 0, 0] > 0.9 and p_occ[0, 0, 2] > 0.8


def test_mirror_flips_left_and_right_only():
    counts = torch.zeros(1, 4, 4, dtype=torch.int8)
    counts[0, 0, 3] = 5  # rightmost row (y < 0), far column
    m = mirror_left_right(counts)
    assert m[0, 3, 3] == 5 and m.sum() == 5


def test_checkpoint_round_trip(tmp_path):
    model, config = build_model("reg-mse", width=4, pool=1, geometry=SMALL, name="tiny")
    torch.manual_seed(1)
    with torch.no_grad():
        for p in model.parameters():
            p.add_(torch.randn_like(p))
    model.eval()
    path = save_checkpoint(tmp_path / "m.pt", model, config, extra={"epoch": 3})
    loaded, cfg = load_checkpoint(path)
    assert cfg == config
    assert read_checkpoint(path)["extra"]["epoch"] == 3
    x = torch.rand(1, 1, 64, 64)
    with torch.no_grad():
        assert torch.equal(model(x), loaded(x))


def test_checkpoint_errors_name_the_file(tmp_path):
    with pytest.raises(CheckpointError, match="missing.pt"):
        load_checkpoint(tmp_path / "missing.pt")
    model, config = build_model("proxmap", width=4, pool=1, geometry=SMALL)
    good = save_checkpoint(tmp_path / "good.pt", model, config)
    truncated = tmp_path / "truncated.pt"
    truncated.write_bytes(good.read_bytes()[:2000])
    with pytest.raises(CheckpointError, match="truncated.pt"):
        load_checkpoint(truncated)
    pickled = tmp_path / "pickled.pt"
    torch.save(model, pickled)  # a whole pickled module: refused, not executed
    with pytest.raises(CheckpointError, match="pickled.pt"):
        load_checkpoint(pickled)
    other = tmp_path / "other.pt"
    torch.save({"weights": torch.zeros(3)}, other)
    with pytest.raises(CheckpointError, match="not a proxmap checkpoint"):
        load_checkpoint(other)
    wider, _ = build_model("proxmap", width=8, pool=1, geometry=SMALL)
    mismatch = save_checkpoint(tmp_path / "mismatch.pt", wider, config)  # config says width 4
    with pytest.raises(CheckpointError, match="do not fit"):
        load_checkpoint(mismatch)
    with pytest.raises(CheckpointError, match="JSON"):
        save_checkpoint(tmp_path / "bad.pt", model, {**config, "when": object()})


def test_grid_predictor_on_its_geometry(tmp_path):
    model, config = build_model("proxmap", width=4, pool=2, geometry=SMALL)
    path = save_checkpoint(tmp_path / "p.pt", model.eval(), config)
    predictor = GridPredictor(path, threads=1)
    assert predictor.geometry == SMALL and predictor.name == "proxmap"
    counts = np.zeros(SMALL.shape, dtype=np.int8)
    counts[10:20, 5:9] = -4
    counts[30, 30] = 7
    pred = predictor.predict(counts)
    assert pred.classes.shape == SMALL.shape and pred.classes.dtype == np.int64
    assert pred.p_free.dtype == np.float32 and np.all((pred.p_free >= 0) & (pred.p_free <= 1))
    kept = completed_classes(counts, pred.classes)
    assert kept[30, 30] == g.OCCUPIED and kept[15, 6] == g.FREE
    # unobserved cells are the model's, untouched
    np.testing.assert_array_equal(kept[40:, 40:], pred.classes[40:, 40:])
    assert predictor.rule.is_argmax  # a classification model without thresholds
    with pytest.raises(InputRejected) as err:
        predictor.predict(np.zeros((32, 32), dtype=np.int8))
    assert err.value.reason == "grid_shape"


def test_grid_predictor_matches_unfused_model(tmp_path):
    torch.manual_seed(2)
    model, config = build_model("reg-bce", width=4, pool=1, geometry=SMALL)
    model.train()(torch.rand(4, 1, 64, 64))  # non-trivial BatchNorm statistics
    path = save_checkpoint(tmp_path / "r.pt", model.eval(), config)
    counts = np.random.default_rng(0).integers(-10, 11, SMALL.shape).astype(np.int8)
    fused = GridPredictor(path).predict(counts)
    plain = GridPredictor(path, fuse=False).predict(counts)
    np.testing.assert_allclose(fused.p_occupied, plain.p_occupied, atol=1e-4)


def test_build_model_refuses_a_grid_too_small_for_the_encoder():
    with pytest.raises(ValueError, match="smaller"):
        build_model("proxmap", pool=2, geometry=g.GridGeometry.from_extent(32, 1.0))


# --- model files that ask for too much ---------------------------------------


def test_parameter_estimates_match_the_built_networks():
    from proxmap_ros.learning.unet import estimated_parameters

    for net in (
        UNet(3, 3, width=4, pool=2),
        UNet(3, 3, width=16),
        UNet(3, 1, width=8, blocks=3, pool=4),
        PatchDiscriminator(4, width=16),
        PatchDiscriminator(6, width=32, layers=4),
    ):
        built = sum(p.numel() for p in net.parameters())
        assert abs(estimated_parameters(net.describe()) - built) <= 0.001 * built + 20


@pytest.mark.parametrize(
    "change, fragment",
    [
        ({"width": 4096, "blocks": 8}, "integer in [1, 256]"),  # the file: tens of GB
        ({"width": 256}, "million parameters is larger than"),
        ({"blocks": 0}, "blocks is 0"),
        ({"width": 2.5}, "width is 2.5"),
        ({"width": True}, "width is True"),
        ({"heads": 3}, "no argument 'heads'"),
        ({"arch": "transformer"}, "unknown network architecture"),
    ],
)
def test_an_oversized_or_odd_architecture_is_refused_before_it_is_built(
    tmp_path, change, fragment
):
    path = save_checkpoint(
        tmp_path / "m.pt", UNet(3, 3, width=4), {"network": UNet(3, 3, width=4).describe()}
    )
    payload = torch.load(path, weights_only=True)
    config = json.loads(payload["config_json"])
    config["network"].update(change)
    payload["config_json"] = json.dumps(config)
    torch.save(payload, path)
    with pytest.raises(CheckpointError) as err:
        load_checkpoint(path)
    assert (
        fragment in str(err.value) and str(path) in str(err.value) and "\n" not in str(err.value)
    )


def test_a_pickled_model_or_a_directory_is_named_for_what_it_is(tmp_path):
    whole = tmp_path / "whole.pt"
    torch.save(UNet(3, 3, width=2), whole)  # torch.save(model): pickled classes
    with pytest.raises(CheckpointError) as err:
        read_checkpoint(whole)
    text = str(err.value)
    assert "pickled Python objects" in text and "weights_only" not in text and "\n" not in text
    with pytest.raises(CheckpointError, match="is a directory"):
        read_checkpoint(tmp_path)

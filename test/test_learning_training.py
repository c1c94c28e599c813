"""Losses on constructed inputs, a tiny training run that lowers the loss, resume, the GAN
variants, the CLI, and DistributedDataParallel with two local CPU (gloo) processes."""

from __future__ import annotations

import csv
import os
import subprocess
import sys

import pytest
import torch
from learning_data import TINY, write_rooms

from proxmap_ros.cli.main import main as proxmap
from proxmap_ros.learning.checkpoint import load_checkpoint, read_checkpoint
from proxmap_ros.learning.losses import GANLoss, reconstruction_loss
from proxmap_ros.learning.training import TrainSettings, train


@pytest.fixture(scope="module")
def rooms(tmp_path_factory):
    base = tmp_path_factory.mktemp("rooms")
    return write_rooms(base / "train", 48, seed=1), write_rooms(base / "val", 16, seed=2)


def tiny(variant="proxmap", **kw):
    base = dict(variant=variant, epochs=3, width=4, pool=1, batch=8, threads=1, progress=False)
    base.update(kw)
    return TrainSettings(**base)


def test_cross_entropy_is_small_for_confident_right_logits_and_large_for_wrong():
    target = torch.tensor([[[0, 2], [1, 0]]])
    right = torch.nn.functional.one_hot(target, 3).permute(0, 3, 1, 2).float() * 20
    wrong = right.roll(1, dims=1)
    assert reconstruction_loss(right, target, "ce", "classification") < 1e-6
    assert reconstruction_loss(wrong, target, "ce", "classification") > 10


def test_regression_losses_on_known_values():
    target = torch.full((1, 1, 2, 2), 0.75)
    logit = torch.full((1, 1, 2, 2), 0.0)  # sigmoid 0.5
    assert reconstruction_loss(logit, target, "mse", "regression").item() == pytest.approx(0.0625)
    assert reconstruction_loss(logit, target, "l1", "regression").item() == pytest.approx(0.25)
    assert reconstruction_loss(logit, target, "bce", "regression").item() == pytest.approx(
        0.6931, abs=1e-4
    )


def test_l1_of_classification_compares_softmax_with_one_hot():
    target = torch.tensor([[[1]]])
    logits = torch.zeros(1, 3, 1, 1)  # softmax 1/3 each
    assert reconstruction_loss(logits, target, "l1", "classification").item() == pytest.approx(
        4 / 9
    )


def test_gan_loss_labels_follow_the_module():
    loss = GANLoss()
    assert set(dict(loss.named_buffers())) == {"real_label", "fake_label"}
    big = torch.full((1, 1, 3, 3), 20.0)
    assert loss(big, True) < 1e-6 and loss(big, False) > 10


def test_tiny_training_lowers_the_loss_and_writes_its_files(rooms, tmp_path):
    out = tmp_path / "run"
    result = train(tiny(epochs=4, lr=3e-3), *rooms, out)
    losses = [r["train_loss"] for r in result["history"]]
    assert losses[-1] < 0.8 * losses[0]
    assert {p.name for p in out.iterdir()} >= {"last.pt", "best.pt", "log.csv", "loss.png"}
    rows = list(csv.DictReader(open(out / "log.csv")))
    assert [int(r["epoch"]) for r in rows] == [1, 2, 3, 4]
    model, config = load_checkpoint(out / "best.pt")
    assert config["variant"] == "proxmap" and config["geometry"]["size"] == TINY.size
    assert config["training"]["data"]["pairs"] == 48
    assert config["training"]["best_epoch"] == result["best_epoch"]


def test_resume_continues_where_the_run_stopped(rooms, tmp_path):
    out = tmp_path / "run"
    first = train(tiny(epochs=2), *rooms, out)
    again = train(tiny(epochs=3), *rooms, out, resume=True)
    assert len(again["history"]) == 3
    key = [(r["epoch"], r["train_loss"], r["val_loss"]) for r in first["history"]]
    assert [(r["epoch"], r["train_loss"], r["val_loss"]) for r in again["history"][:2]] == key
    assert read_checkpoint(out / "last.pt")["config"]["training"]["epochs_trained"] == 3
    # the same three epochs in one go give the same weights: data order and flips are seeded
    straight = train(tiny(epochs=3), *rooms, tmp_path / "straight")
    assert straight["history"][-1]["train_loss"] == pytest.approx(
        again["history"][-1]["train_loss"], rel=1e-4
    )


def test_early_stopping_and_time_budget(rooms, tmp_path):
    stopped = train(tiny(epochs=50, lr=1e-9, patience=1), *rooms, tmp_path / "es")
    assert stopped["stop_reason"] == "early stopping" and len(stopped["history"]) < 50
    budget = train(tiny(epochs=50, time_budget_s=0.0), *rooms, tmp_path / "tb")
    assert budget["stop_reason"] == "time budget" and len(budget["history"]) == 1


@pytest.mark.parametrize("variant", ["class-gan", "reg-gan", "reg-bce"])
def test_other_variants_train_one_epoch(rooms, tmp_path, variant):
    result = train(tiny(variant, epochs=1, batch=4, max_pairs=16), *rooms, tmp_path / variant)
    assert torch.isfinite(torch.tensor(result["history"][0]["train_loss"]))
    payload = read_checkpoint(tmp_path / variant / "last.pt")
    assert ("discriminator" in payload["extra"]) == variant.endswith("gan")
    # the shipped file holds the generator only
    assert not any(
        k.startswith("model.")
        for k in read_checkpoint(tmp_path / variant / "best.pt")["state_dict"]
    )


def test_cli_refuses_to_overwrite_a_run_without_resume(rooms, tmp_path, capsys):
    args = [
        "train",
        "--data",
        str(rooms[0]),
        "--val",
        str(rooms[1]),
        "--out",
        str(tmp_path / "r"),
        "--epochs",
        "1",
        "--width",
        "4",
        "--pool",
        "1",
        "--threads",
        "1",
        "--quiet",
        "--max-pairs",
        "8",
        "--export",
        str(tmp_path / "m.pt"),
    ]
    assert proxmap(args) == 0
    assert (tmp_path / "m.pt").exists()
    assert proxmap(args) == 2
    assert "--resume" in capsys.readouterr().err
    assert proxmap(args[:-2] + ["--resume", "--epochs", "2"]) == 0
    assert (
        proxmap(
            [
                "train",
                "--data",
                str(tmp_path / "nope"),
                "--val",
                str(rooms[1]),
                "--out",
                str(tmp_path / "x"),
            ]
        )
        == 2
    )


def test_distributed_training_with_two_cpu_processes(rooms, tmp_path):
    out = tmp_path / "ddp"
    env = dict(os.environ, OMP_NUM_THREADS="1")
    cmd = [
        sys.executable,
        "-m",
        "torch.distributed.run",
        "--standalone",
        "--nproc_per_node",
        "2",
        "-m",
        "proxmap_ros.cli.main",
        "train",
        "--data",
        str(rooms[0]),
        "--val",
        str(rooms[1]),
        "--out",
        str(out),
        "--epochs",
        "2",
        "--width",
        "4",
        "--pool",
        "1",
        "--threads",
        "1",
        "--batch",
        "4",
        "--max-pairs",
        "32",
        "--quiet",
        "--device",
        "cpu",
    ]
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=240)
    assert done.returncode == 0, done.stderr[-3000:]
    config = read_checkpoint(out / "last.pt")["config"]
    assert config["training"]["world_size"] == 2
    history = [r for r in csv.DictReader(open(out / "log.csv"))]
    assert len(history) == 2
    # 32 pairs split over 2 ranks, 4 per batch: both ranks' maps are counted in the throughput
    assert done.stdout.count("epoch 1:") == 1  # only rank 0 reports

"""The UNet of ProxMaP and the PatchGAN discriminator of its pix2pix variants, from small parts.

The paper uses a UNet with a 5-block encoder and a 5-block decoder on 256 x 256 grids. Here the
encoder is a full-resolution stem followed by five ``Down`` blocks (256 -> 8 cells per side) and
the decoder five ``Up`` blocks back to full resolution, each joined to the encoder output of its
scale by a skip connection. Width (channels of the first block; deeper blocks double it up to 8x)
and input resolution are parameters because the paper's 64-wide network needs about a second per
grid on a 2-core CPU, which no robot can afford at sensor rate.

``pool=2`` runs the whole UNet on a 2x2-averaged grid (128 x 128 for the paper's grid) and maps the
result back to the full grid by bilinear upsampling plus a small full-resolution head that also
sees the unpooled input, so sharp observed edges are not lost. The grid on the wire stays 256.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import nn
from torch.nn import functional as F

ENCODER_BLOCKS = 5  # the paper's 5-block encoder / 5-block decoder
MAX_WIDTH_FACTOR = 8  # channels stop doubling at 8x the base width (as pix2pix's ngf * 8)


class DoubleConv(nn.Module):
    """(3x3 conv -> BatchNorm -> ReLU) twice; the unit every block is made of."""

    def __init__(self, in_channels: int, out_channels: int):
        super().__init__()
        self.block = nn.Sequential(
            nn.Conv2d(in_channels, out_channels, 3, padding=1, bias=False),
            nn.BatchNorm2d(out_channels),
            nn.ReLU(inplace=True),
            nn.Conv2d(out_channels, out_channels, 3, padding=1, bias=False),
            nn.BatchNorm2d(out_channels),
            nn.ReLU(inplace=True),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.block(x)


class Down(nn.Module):
    """Halve the resolution (2x2 max pool), then a DoubleConv."""

    def __init__(self, in_channels: int, out_channels: int):
        super().__init__()
        self.pool = nn.MaxPool2d(2)
        self.conv = DoubleConv(in_channels, out_channels)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.conv(self.pool(x))


class Up(nn.Module):
    """Double the resolution (bilinear), join the skip of that scale, then a DoubleConv.

    The upsampled map is padded to the skip's size so odd grid sizes still line up.
    """

    def __init__(self, in_channels: int, skip_channels: int, out_channels: int):
        super().__init__()
        self.conv = DoubleConv(in_channels + skip_channels, out_channels)

    def forward(self, x: torch.Tensor, skip: torch.Tensor) -> torch.Tensor:
        x = F.interpolate(x, scale_factor=2.0, mode="bilinear", align_corners=False)
        dy = skip.shape[-2] - x.shape[-2]
        dx = skip.shape[-1] - x.shape[-1]
        if dy or dx:
            x = F.pad(x, [dx // 2, dx - dx // 2, dy // 2, dy - dy // 2])
        return self.conv(torch.cat([skip, x], dim=1))


class OutConv(nn.Module):
    """1x1 convolution to the output channels (class logits or one probability logit)."""

    def __init__(self, in_channels: int, out_channels: int):
        super().__init__()
        self.conv = nn.Conv2d(in_channels, out_channels, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.conv(x)


def block_channels(width: int, blocks: int = ENCODER_BLOCKS) -> list[int]:
    """Channels of the stem and of each encoder block: width, 2w, 4w, 8w, 8w, 8w."""
    return [width * min(2**k, MAX_WIDTH_FACTOR) for k in range(blocks + 1)]


class UNet(nn.Module):
    """Encoder-decoder with skips. Returns raw outputs (logits); losses and inference add the
    softmax / sigmoid so the numerically stable fused losses can be used in training."""

    def __init__(
        self,
        in_channels: int,
        out_channels: int,
        width: int = 16,
        pool: int = 1,
        blocks: int = ENCODER_BLOCKS,
    ):
        super().__init__()
        if width < 1 or blocks < 1:
            raise ValueError(
                f"UNet needs width >= 1 and blocks >= 1, got width={width}, blocks={blocks}"
            )
        if pool not in (1, 2, 4):
            raise ValueError(f"UNet pool must be 1, 2 or 4, got {pool}")
        self.in_channels = in_channels
        self.out_channels = out_channels
        self.width = width
        self.pool = pool
        self.blocks = blocks
        ch = block_channels(width, blocks)
        self.stem = DoubleConv(in_channels, ch[0])
        self.downs = nn.ModuleList(Down(ch[k], ch[k + 1]) for k in range(blocks))
        self.ups = nn.ModuleList(Up(ch[k + 1], ch[k], ch[k]) for k in reversed(range(blocks)))
        self.head = OutConv(ch[0], out_channels)
        if pool > 1:
            # full-resolution head: upsampled outputs + the unpooled input -> outputs
            self.refine: nn.Sequential | None = nn.Sequential(
                nn.Conv2d(out_channels + in_channels, ch[0], 3, padding=1),
                nn.ReLU(inplace=True),
                nn.Conv2d(ch[0], out_channels, 1),
            )
        else:
            self.refine = None

    @property
    def min_size(self) -> int:
        """Smallest grid side the encoder can halve ``blocks`` times (times the pooling)."""
        return self.pool * 2**self.blocks

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        full = x
        if self.pool > 1:
            x = F.avg_pool2d(x, self.pool)
        skips = [self.stem(x)]
        for down in self.downs:
            skips.append(down(skips[-1]))
        y = skips.pop()
        for up in self.ups:
            y = up(y, skips.pop())
        y = self.head(y)
        if self.refine is not None:
            y = F.interpolate(y, size=full.shape[-2:], mode="bilinear", align_corners=False)
            y = y + self.refine(torch.cat([y, full], dim=1))
        return y

    def describe(self) -> dict[str, Any]:
        """The constructor arguments, for the checkpoint config."""
        return {
            "arch": "unet",
            "in_channels": self.in_channels,
            "out_channels": self.out_channels,
            "width": self.width,
            "pool": self.pool,
            "blocks": self.blocks,
        }


class PatchDiscriminator(nn.Module):
    """pix2pix's 70x70 PatchGAN (``NLayerDiscriminator``): judges overlapping patches of the
    (input, output) pair as real or fake, one logit per patch."""

    def __init__(self, in_channels: int, width: int = 16, layers: int = 3):
        super().__init__()
        seq: list[nn.Module] = [
            nn.Conv2d(in_channels, width, 4, stride=2, padding=1),
            nn.LeakyReLU(0.2, inplace=True),
        ]
        mult = 1
        for n in range(1, layers + 1):
            prev, mult = mult, min(2**n, 8)
            stride = 2 if n < layers else 1
            seq += [
                nn.Conv2d(width * prev, width * mult, 4, stride=stride, padding=1, bias=False),
                nn.BatchNorm2d(width * mult),
                nn.LeakyReLU(0.2, inplace=True),
            ]
        seq += [nn.Conv2d(width * mult, 1, 4, stride=1, padding=1)]
        self.model = nn.Sequential(*seq)
        self.in_channels = in_channels
        self.width = width
        self.layers = layers

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.model(x)

    def describe(self) -> dict[str, Any]:
        return {
            "arch": "patchgan",
            "in_channels": self.in_channels,
            "width": self.width,
            "layers": self.layers,
        }


# Sane bounds on an architecture read from a model file, checked before anything is allocated: a
# JSON-valid config may ask for any size (width 4096 with 8 blocks wants tens of GB), and building
# it first would mean minutes of allocation, an out-of-memory kill or a 52-line traceback instead
# of one line. The shipped models are width 4-32 with 5 blocks; the paper's is width 64.
ARCH_LIMITS = {
    "unet": {
        "in_channels": (1, 16),
        "out_channels": (1, 16),
        "width": (1, 256),
        "pool": (1, 4),
        "blocks": (1, 7),
    },
    "patchgan": {"in_channels": (1, 16), "width": (1, 256), "layers": (1, 6)},
}
#: 100 million parameters (400 MB of float32): three times the paper's width-64 UNet
MAX_PARAMETERS = 100_000_000


def _conv_parameters(c_in: int, c_out: int, k: int = 3) -> int:
    # weights, plus a BatchNorm's scale and shift (or a bias)
    return k * k * c_in * c_out + 2 * c_out


def estimated_parameters(arch: dict[str, Any]) -> int:
    """Parameter count of a described network, from its arguments alone (nothing is built)."""
    if arch.get("arch") == "patchgan":
        width, layers, total, mult = int(arch.get("width", 16)), int(arch.get("layers", 3)), 0, 1
        total = _conv_parameters(int(arch["in_channels"]), width, 4)
        for n in range(1, layers + 1):
            prev, mult = mult, min(2**n, 8)
            total += _conv_parameters(width * prev, width * mult, 4)
        return total + _conv_parameters(width * mult, 1, 4)
    c_in, c_out = int(arch["in_channels"]), int(arch["out_channels"])
    ch = block_channels(int(arch.get("width", 16)), int(arch.get("blocks", ENCODER_BLOCKS)))

    def double(a: int, b: int) -> int:
        return _conv_parameters(a, b) + _conv_parameters(b, b)

    total = double(c_in, ch[0]) + sum(double(ch[k], ch[k + 1]) for k in range(len(ch) - 1))
    total += sum(double(ch[k + 1] + ch[k], ch[k]) for k in range(len(ch) - 1))
    total += ch[0] * c_out + c_out
    if int(arch.get("pool", 1)) > 1:
        total += _conv_parameters(c_out + c_in, ch[0]) + ch[0] * c_out + c_out
    return total


def check_architecture(arch: dict[str, Any]) -> None:
    """Refuse (ValueError, one sentence) an architecture outside ``ARCH_LIMITS`` or larger than
    ``MAX_PARAMETERS``, before anything is built."""
    kind = str(arch.get("arch"))
    limits = ARCH_LIMITS.get(kind)
    if limits is None:
        raise ValueError(f"unknown network architecture {kind!r}")
    unknown = sorted(set(arch) - set(limits) - {"arch"})
    if unknown:
        raise ValueError(f"{kind} has no argument {', '.join(map(repr, unknown))}")
    wrong = []
    for name, (low, high) in limits.items():
        value = arch.get(name, low)
        if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
            wrong.append(f"{name} is {value!r} (a sane model has an integer in [{low}, {high}])")
    if wrong:
        raise ValueError(f"{kind} {', '.join(wrong)}")
    n = estimated_parameters(arch)
    if n > MAX_PARAMETERS:
        raise ValueError(
            f"{kind} of {n / 1e6:.0f} million parameters is larger than the "
            f"{MAX_PARAMETERS / 1e6:.0f} "
            "million allowed; refused before allocating it"
        )


def build_network(arch: dict[str, Any]) -> nn.Module:
    """A network from its ``describe()`` dict (what the checkpoint config stores), checked against
    sane bounds first (``check_architecture``)."""
    if not isinstance(arch, dict):
        raise ValueError(f"a network description must be a mapping, got {type(arch).__name__}")
    check_architecture(arch)
    kind = arch.get("arch")
    args = {k: v for k, v in arch.items() if k != "arch"}
    if kind == "unet":
        return UNet(**args)
    if kind == "patchgan":
        return PatchDiscriminator(**args)
    raise ValueError(f"unknown network architecture {kind!r}")


def fuse_batchnorm(model: nn.Module) -> nn.Module:
    """Fold every eval-mode BatchNorm into the convolution before it (inference only).

    Same outputs (to float rounding), fewer passes over memory, which a CPU forward pass is
    bound by.
    """
    for module in model.modules():
        if not isinstance(module, nn.Sequential):
            continue
        layers = list(module)
        for idx in range(len(layers) - 1):
            conv, bn = layers[idx], layers[idx + 1]
            if isinstance(conv, nn.Conv2d) and isinstance(bn, nn.BatchNorm2d):
                fused = torch.nn.utils.fusion.fuse_conv_bn_eval(conv.eval(), bn.eval())
                module[idx] = fused
                module[idx + 1] = nn.Identity()
    return model

"""IncidenceNet: image -> per-cell unit rays (the incidence field) on a stride-4 or stride-8 grid.

Architecture: EfficientNet-Lite0 encoder (features at strides 4, 8, 16, 32), a light FPN
decoder (1x1 laterals to ``decoder_channels``, top-down bilinear upsampling and addition, one
depthwise-separable 3x3 refinement per level, an optional global-context term at stride 32),
and a head that predicts the two *tangents* ``(tx, ty) = (vx / vz, vy / vz)`` per cell. The
ray is ``normalise([tx, ty, 1])``, so ``vz > 0`` by construction and the tangents the solvers
threshold are what the network outputs (:meth:`IncidenceNet.forward_tangents`).

Output cell ``(j, i)`` of a ``stride``-``s`` grid stands for input pixel
``((j + 0.5) s - 0.5, (i + 0.5) s - 0.5)``: the grid is the padded input resized by ``1/s``
(see :func:`wildcam.model.preprocess.output_grid_intrinsics`). The network is trained to
produce the field on that grid; nothing in it depends on the convention beyond that.
"""

from __future__ import annotations

from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from .efficientnet_lite import EfficientNetLite0, load_imagenet_weights

__all__ = ["IncidenceNet", "cell_coordinates", "default_conf", "tangents_to_rays"]

#: Architecture options of :class:`IncidenceNet`; ``config`` records them all.
default_conf: dict[str, Any] = {
    "encoder": "efficientnet_lite0",
    "stride": 4,  # output stride: 4 or 8
    "decoder_channels": 128,  # width of the FPN levels
    "head_channels": 64,  # width of the prediction head
    "global_context": True,  # add a pooled stride-32 vector to the coarsest level
    "encoder_head": True,  # use the 1280-channel pretrained head output at stride 32
    "padding": "same",  # encoder conv padding: "same" (TF, as the weights expect) or "symmetric"
    "drop_path": 0.0,  # encoder stochastic depth (training only)
    # add a per-image linear field ``(sx * u, sy * v)`` regressed from the pooled stride-32
    # features, with ``(u, v)`` the cell centres relative to the input's centre over half its
    # long side: a direct path to a pinhole-shaped field whose slope is the field of view
    "global_slope": False,
    # add each cell's position ``(u, v)`` (as for ``global_slope``) to every FPN level through a
    # 1x1 convolution, so that the network need not infer where it is from the border padding
    # (the shipped weights shift their principal point by the input's shape; docs/model_history.md,
    # session 22). Zero-initialised: added to a trained network, it keeps its output
    "coord_channels": False,
}


def tangents_to_rays(tangents: torch.Tensor) -> torch.Tensor:
    """``(B, 2, h, w)`` tangents ``(tx, ty)`` -> ``(B, 3, h, w)`` unit rays ``[tx, ty, 1] / norm``."""
    ones = torch.ones_like(tangents[:, :1])
    return F.normalize(torch.cat([tangents, ones], dim=1), dim=1)


class _ConvBNReLU(nn.Sequential):
    def __init__(self, in_ch: int, out_ch: int, kernel: int = 1, groups: int = 1, act: bool = True) -> None:
        layers: list[nn.Module] = [
            nn.Conv2d(in_ch, out_ch, kernel, padding=kernel // 2, groups=groups, bias=False),
            nn.BatchNorm2d(out_ch),
        ]
        if act:
            layers.append(nn.ReLU(inplace=True))
        super().__init__(*layers)


class _SepConv(nn.Sequential):
    """Depthwise 3x3 + pointwise 1x1, each with BN and ReLU: ``(B, C, h, w) -> (B, out, h, w)``."""

    def __init__(self, channels: int, out_ch: int | None = None) -> None:
        out_ch = channels if out_ch is None else out_ch
        super().__init__(_ConvBNReLU(channels, channels, 3, groups=channels), _ConvBNReLU(channels, out_ch, 1))


class IncidenceNet(nn.Module):
    """Predict the incidence field of a normalised image.

    Args:
        pretrained: load the ImageNet EfficientNet-Lite0 weights into the encoder (strictly;
            only the unused classifier ``_fc`` is dropped, by name).
        stride: output stride, 4 or 8.
        **conf: overrides of :data:`default_conf` (an unknown key raises ``ValueError``).

    ``forward(x)``: ``x`` is ``(B, 3, H, W)`` float, ImageNet-normalised, with ``H`` and ``W``
    multiples of 32; returns ``(B, 3, H / stride, W / stride)`` unit rays with ``z > 0``.
    Works with ``channels_last`` inputs and modules (``model.to(memory_format=torch.channels_last)``).

    ``config`` is a plain dict of the architecture: ``IncidenceNet.from_config(net.config)``
    rebuilds the same module (without weights) for a checkpoint's state dict.

    >>> net = IncidenceNet(pretrained=False, stride=8).eval()
    >>> net(torch.zeros(1, 3, 64, 96)).shape
    torch.Size([1, 3, 8, 12])
    """

    def __init__(self, pretrained: bool = True, stride: int = 4, **conf: Any) -> None:
        super().__init__()
        unknown = set(conf) - set(default_conf)
        if unknown:
            raise ValueError(f"unknown IncidenceNet option(s) {sorted(unknown)}; valid: {sorted(default_conf)}")
        config = {**default_conf, **conf, "stride": int(stride)}
        if config["stride"] not in (4, 8):
            raise ValueError(f"stride must be 4 or 8, got {stride}")
        if config["encoder"] != "efficientnet_lite0":
            raise ValueError(f"encoder must be 'efficientnet_lite0', got {config['encoder']!r}")
        self.config: dict[str, Any] = config
        self.stride: int = config["stride"]

        self.encoder = EfficientNetLite0(
            padding=config["padding"], head=config["encoder_head"], drop_path=config["drop_path"]
        )
        if pretrained:
            load_imagenet_weights(self.encoder)

        c = int(config["decoder_channels"])
        # Levels used, fine to coarse: strides 4, 8, 16, 32 (stride-8 output skips the first).
        self._first_level = 0 if self.stride == 4 else 1
        enc_channels = self.encoder.channels[self._first_level :]
        self.laterals = nn.ModuleList(_ConvBNReLU(ch, c, 1, act=False) for ch in enc_channels)
        self.refine = nn.ModuleList(_SepConv(c) for _ in enc_channels[:-1])
        self.context: nn.Module | None = None
        if config["global_context"]:
            self.context = nn.Sequential(nn.Conv2d(enc_channels[-1], c, 1), nn.ReLU(inplace=True))
        h = int(config["head_channels"])
        self.head = nn.Sequential(_SepConv(c, h), nn.Conv2d(h, 2, 1))
        self.coords: nn.ModuleList | None = None
        if config["coord_channels"]:
            self.coords = nn.ModuleList(nn.Conv2d(2, c, 1, bias=False) for _ in enc_channels)
        self.slope: nn.Module | None = None
        if config["global_slope"]:
            self.slope = nn.Sequential(nn.Linear(enc_channels[-1], h), nn.ReLU(inplace=True), nn.Linear(h, 2))
        self._init_decoder()

    @classmethod
    def from_config(cls, config: dict[str, Any], pretrained: bool = False) -> IncidenceNet:
        """Rebuild a network from its :attr:`config` (weights are not restored)."""
        conf = dict(config)
        stride = conf.pop("stride", default_conf["stride"])
        return cls(pretrained=pretrained, stride=stride, **conf)

    def _init_decoder(self) -> None:
        for module in (self.laterals, self.refine, self.context, self.head, self.slope, self.coords):
            if module is None:
                continue
            for m in module.modules():
                if isinstance(m, nn.Conv2d):
                    nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
                    if m.bias is not None:
                        nn.init.zeros_(m.bias)
                elif isinstance(m, nn.BatchNorm2d):
                    nn.init.ones_(m.weight)
                    nn.init.zeros_(m.bias)
        # Start from (near) zero tangents: every ray along the optical axis.
        last = self.head[-1]
        nn.init.normal_(last.weight, std=1e-3)
        nn.init.zeros_(last.bias)
        if self.slope is not None:  # starts as no change: added to a trained network, it keeps its output
            nn.init.zeros_(self.slope[-1].weight)
            nn.init.zeros_(self.slope[-1].bias)
        if self.coords is not None:  # likewise
            for conv in self.coords:
                nn.init.zeros_(conv.weight)

    @property
    def uses_valid_size(self) -> bool:
        """Whether the output depends on ``valid_size`` (``coord_channels`` or ``global_slope``)."""
        return self.coords is not None or self.slope is not None

    def forward_tangents(self, x: torch.Tensor, valid_size: torch.Tensor | None = None) -> torch.Tensor:
        """``(B, 3, H, W)`` normalised images -> ``(B, 2, H / stride, W / stride)`` tangents.

        ``valid_size``: ``(B, 2)`` width and height in input pixels of each image's unpadded part
        (the top-left block, :attr:`~wildcam.model.preprocess.ImageLayout.resized_size`); None:
        the whole input. Only ``coord_channels`` and ``global_slope`` read it.
        """
        if x.ndim != 4 or x.shape[1] != 3:
            raise ValueError(f"expected (B, 3, H, W) images, got shape {tuple(x.shape)}")
        if x.shape[-2] % 32 or x.shape[-1] % 32:
            raise ValueError(f"image height and width must be multiples of 32, got {tuple(x.shape[-2:])}")
        if self.uses_valid_size:  # the shipped network reads no positions: nothing to build
            if valid_size is None:
                valid_size = torch.tensor([[x.shape[-1], x.shape[-2]]] * x.shape[0], dtype=torch.float32)
            valid_size = torch.as_tensor(valid_size, dtype=torch.float32, device=x.device).reshape(x.shape[0], 2)
        features = self.encoder(x)[self._first_level :]
        y = self.laterals[-1](features[-1])
        if self.context is not None:
            y = y + self.context(features[-1].mean(dim=(2, 3), keepdim=True))
        y = self._with_coordinates(y, len(features) - 1, x.shape[-1], valid_size)
        for level in range(len(features) - 2, -1, -1):
            lateral = self.laterals[level](features[level])
            y = lateral + F.interpolate(y, size=lateral.shape[-2:], mode="bilinear", align_corners=False)
            y = self.refine[level](self._with_coordinates(y, level, x.shape[-1], valid_size))
        tangents = self.head(y)
        if self.slope is not None and valid_size is not None:
            uv = cell_coordinates(valid_size, tangents.shape[-2:], self.stride).to(tangents.dtype)
            tangents = tangents + self.slope(features[-1].mean(dim=(2, 3)))[:, :, None, None] * uv
        return tangents

    def _with_coordinates(
        self, y: torch.Tensor, level: int, width: int, valid_size: torch.Tensor | None
    ) -> torch.Tensor:
        """``y`` plus the level's projection of its cells' coordinates (``coord_channels``)."""
        if self.coords is None or valid_size is None:
            return y
        stride = width // y.shape[-1]  # input pixels per cell of this level
        uv = cell_coordinates(valid_size, y.shape[-2:], stride).to(y.dtype)
        return y + self.coords[level](uv.contiguous(memory_format=torch.channels_last))

    def forward(self, x: torch.Tensor, valid_size: torch.Tensor | None = None) -> torch.Tensor:
        """``(B, 3, H, W)`` normalised images -> ``(B, 3, H / stride, W / stride)`` unit rays, ``z > 0``
        (``valid_size`` as for :meth:`forward_tangents`)."""
        return tangents_to_rays(self.forward_tangents(x, valid_size))


def cell_coordinates(valid_size: torch.Tensor, grid_size: tuple[int, int], stride: int) -> torch.Tensor:
    """Positions of a stride-``stride`` grid's cells relative to each image's centre.

    Args:
        valid_size: ``(B, 2)`` width and height of each image's unpadded part, input pixels.
        grid_size: ``(h, w)`` cells of the grid (the padded input over ``stride``).
        stride: input pixels per cell.

    Returns:
        ``(B, 2, h, w)``: ``u = (x - (W - 1) / 2) / (max(W, H) / 2)`` and likewise ``v`` with
        ``(W - 1) / 2`` replaced by ``(H - 1) / 2``, where cell ``(i, j)`` stands for input pixel
        ``x = (j + 0.5) stride - 0.5``, ``y = (i + 0.5) stride - 0.5`` and ``W, H`` is the image's
        valid size: 0 at the image's centre, +-1 at the ends of its long side.
    """
    h, w = int(grid_size[0]), int(grid_size[1])
    valid = valid_size.to(torch.float32)
    half = 0.5 * valid.amax(dim=1)  # (B,)
    xs = (torch.arange(w, device=valid.device, dtype=torch.float32) + 0.5) * stride - 0.5
    ys = (torch.arange(h, device=valid.device, dtype=torch.float32) + 0.5) * stride - 0.5
    u = (xs[None, :] - (valid[:, :1] - 1) / 2) / half[:, None]  # (B, w)
    v = (ys[None, :] - (valid[:, 1:] - 1) / 2) / half[:, None]  # (B, h)
    return torch.stack([u[:, None, :].expand(-1, h, -1), v[:, :, None].expand(-1, -1, w)], dim=1)

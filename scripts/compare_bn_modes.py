"""The field's principal-point shift on the training stream with the decoder's batch norms in
train mode (each batch's own statistics, as the network was trained) and in eval mode (the
running statistics, as :class:`~wildcam.calibrator.Calibrator` runs it).

Each batch of the stream has one input shape. A decoder batch norm in train mode subtracts that
batch's mean, which for position-dependent features depends on the shape; eval mode subtracts one
running mean for all shapes. Measured in session 23 on the shipped weights (60 batches of 8 views
of the training panoramas, long side 320; median shift in network pixels):

    aspect      train mode dx / dy     eval mode dx / dy
    < 0.9          +4 / -5               -15 / +22
    0.9-1.2        +1 / +12              +11 / +26
    1.2-1.6        -2 / -2               +10 / +6
    1.6-2.5       +11 / +1               +17 / -4
    > 2.5          +1 / -2               +19 / -16

so the shift that ``scripts/measure_field_offset.py`` tabulates is made by the switch to eval
mode. ``TrainConfig.freeze_decoder_bn`` trains with eval-mode decoder batch norms.

Usage: ``python scripts/compare_bn_modes.py [--weights W] [--config C] [--batches 60]``
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from wildcam.data.panorama_views import panorama_paths
from wildcam.model.weights import load_network
from wildcam.train import TrainingStream, _set_train_mode, field_lines, load_config, make_batch

REPO = Path(__file__).resolve().parents[1]
ASPECT_BANDS = ((0.0, 0.9), (0.9, 1.2), (1.2, 1.6), (1.6, 2.5), (2.5, 99.0))


def principal_point_shift(tangents: torch.Tensor, mask: torch.Tensor, grid_k: torch.Tensor, stride: int) -> np.ndarray:
    """``(B, 2)`` shift of the least-squares principal point of ``(B, 2, h, w)`` tangents from the
    true one (``grid_k``: ``(fx, fy, cx, cy)`` in cells), in network-input pixels."""
    ax, bx, ay, by = field_lines(tangents, mask)
    cx, cy = grid_k[:, 2].to(tangents.dtype), grid_k[:, 3].to(tangents.dtype)
    return (torch.stack([-bx / ax - cx, -by / ay - cy], dim=1) * stride).numpy()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--weights", type=Path, help="weights file (default: the shipped model)")
    parser.add_argument("--config", type=Path, default=REPO / "configs" / "lite0_cpu_s5_edits.json",
                        help="the training config whose rendered views to use (its real photos are left out)")
    parser.add_argument("--batches", type=int, default=60)
    parser.add_argument("--long-side", type=int, default=320)
    parser.add_argument("--seed", type=int, default=4321)
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    cfg = replace(load_config(args.config), seed=args.seed, p_calibrated=0.0, long_sides=[args.long_side])
    panoramas = [p for i, p in enumerate(panorama_paths(cfg.panorama_root)) if i % cfg.holdout_every != 0]
    stream = TrainingStream(cfg, panoramas, [])
    network, _ = load_network(args.weights)
    rows: dict[str, list[tuple[float, float, float]]] = {"train": [], "eval": []}
    for step in range(args.batches):
        _, samples = stream.batch(step)
        images, _, mask, grid_k = make_batch(samples, args.long_side, network.stride)
        aspect = samples[0][1].width / samples[0][1].height
        for mode in rows:
            if mode == "train":
                _set_train_mode(network, freeze_encoder_bn=True)
            else:
                network.eval()
            with torch.no_grad():
                shift = principal_point_shift(network.forward_tangents(images), mask, grid_k, network.stride)
            rows[mode].extend((aspect, float(dx), float(dy)) for dx, dy in shift)
    print("median shift of the field's principal point, network pixels (dx right, dy down)")
    print(f"{'aspect':>10} {'n':>4} | {'train-mode BN dx / dy':>22} | {'eval-mode BN dx / dy':>21}")
    table = {mode: np.asarray(values) for mode, values in rows.items()}
    for lo, hi in ASPECT_BANDS:
        inside = (table["train"][:, 0] >= lo) & (table["train"][:, 0] < hi)
        if not inside.any():
            continue
        cells = [f"{np.median(table[m][inside, 1]):+8.1f} / {np.median(table[m][inside, 2]):+6.1f}" for m in rows]
        print(f"{lo:4.1f}-{hi:<5.1f} {int(inside.sum()):4d} | {cells[0]:>22} | {cells[1]:>21}")


if __name__ == "__main__":
    main()

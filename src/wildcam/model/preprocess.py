"""Network input preparation and the intrinsics of the network's output grid.

A photo of ``W x H`` pixels is resized to ``w_r x h_r = round(W s) x round(H s)`` with
``s = long_side / max(W, H)`` (aspect kept; the exact per-axis factors are ``w_r / W`` and
``h_r / H``; a side that would come out under ``MIN_RESIZED_SIDE`` pixels, a strip of more than
10:1, is stretched to it instead, so the network's output always has cells on both axes),
ImageNet-normalised, and zero-padded at the bottom/right to ``Wp x Hp``, multiples
of ``multiple``. A stride-``k`` network output of ``Wp / k x Hp / k`` cells is that canvas
resized by ``1 / k``: cell ``(j, i)`` is centred on canvas pixel ``((j + 0.5) k - 0.5,
(i + 0.5) k - 0.5)``. Each step is an edit from :mod:`wildcam.camera` (resize, pad, resize), so
the output grid's intrinsics and their inverse are exact affine maps of K.

>>> import numpy as np
>>> from wildcam.camera import Intrinsics
>>> prep = prepare_image(np.zeros((376, 1241, 3), np.uint8))
>>> prep.resized_size, prep.padded_size, tuple(prep.tensor.shape)
((320, 97), (320, 128), (3, 128, 320))
>>> cam = Intrinsics(718.856, 718.856, 607.1928, 185.2157, 1241, 376)
>>> grid = output_grid_intrinsics(prep, cam, stride=4)
>>> grid.size, valid_output_size(prep, stride=4)
((80, 32), (80, 24))
>>> back = intrinsics_to_original(prep, grid, stride=4)
>>> bool(np.allclose(back.K, cam.K, rtol=0, atol=1e-9))
True
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
import torch

from wildcam.camera import Intrinsics, resize_transform

__all__ = [
    "IMAGENET_MEAN",
    "IMAGENET_STD",
    "MIN_RESIZED_SIDE",
    "ImageLayout",
    "PreparedImage",
    "image_layout",
    "prepare_image",
    "resize_for_network",
    "normalise_resized",
    "normalised_batch",
    "turned_for_network",
    "stack_prepared",
    "output_size",
    "valid_output_size",
    "output_grid_transform",
    "output_grid_intrinsics",
    "intrinsics_to_original",
]

#: ImageNet RGB mean and standard deviation, for images scaled to [0, 1].
IMAGENET_MEAN: tuple[float, float, float] = (0.485, 0.456, 0.406)
IMAGENET_STD: tuple[float, float, float] = (0.229, 0.224, 0.225)

#: The shorter side of the network input is at least this many pixels (at most the photo's own
#: side): at the default long side of 320 only strips of more than 10:1 reach it.
MIN_RESIZED_SIDE = 32


@dataclass(frozen=True)
class ImageLayout:
    """Sizes ``(width, height)`` in pixels of an image on its way into the network.

    Attributes:
        original_size: the photo, ``(W, H)``.
        resized_size: after the aspect-keeping resize, ``(w_r, h_r)``.
        padded_size: the canvas after bottom/right zero padding, ``(Wp, Hp)``.
    """

    original_size: tuple[int, int]
    resized_size: tuple[int, int]
    padded_size: tuple[int, int]

    @property
    def scale(self) -> tuple[float, float]:
        """Exact per-axis resize factors ``(w_r / W, h_r / H)``."""
        (w, h), (wr, hr) = self.original_size, self.resized_size
        return wr / w, hr / h


@dataclass(frozen=True, eq=False)
class PreparedImage(ImageLayout):
    """An :class:`ImageLayout` with its network input.

    Attributes:
        tensor: ``(3, Hp, Wp)`` float32, ImageNet-normalised RGB; zeros in the padding.
    """

    tensor: torch.Tensor

    # Identity semantics: two prepared images are not "equal" just because their sizes are.
    __eq__ = object.__eq__
    __hash__ = object.__hash__

    @property
    def layout(self) -> ImageLayout:
        """The sizes alone, as a plain (comparable, hashable) :class:`ImageLayout`."""
        return ImageLayout(self.original_size, self.resized_size, self.padded_size)


def image_layout(width: int, height: int, long_side: int = 320, multiple: int = 32) -> ImageLayout:
    """The sizes :func:`prepare_image` gives a ``width x height`` photo (no pixels needed)."""
    if width <= 0 or height <= 0:
        raise ValueError(f"image size must be positive, got {width}x{height}")
    if long_side <= 0 or multiple <= 0:
        raise ValueError(f"long_side and multiple must be positive, got {long_side}, {multiple}")
    s = long_side / max(width, height)
    wr, hr = (max(round(side * s), min(MIN_RESIZED_SIDE, side)) for side in (width, height))
    return ImageLayout((int(width), int(height)), (wr, hr), (_padded(wr, multiple), _padded(hr, multiple)))


def _padded(side: int, multiple: int) -> int:
    """``side`` rounded up to a multiple of ``multiple`` (the bottom/right padding's extent)."""
    return -(-side // multiple) * multiple


def prepare_image(
    image: np.ndarray,
    long_side: int = 320,
    multiple: int = 32,
    *,
    mean: Sequence[float] = IMAGENET_MEAN,
    std: Sequence[float] = IMAGENET_STD,
) -> PreparedImage:
    """Resize, normalise and pad one photo for the network.

    Args:
        image: ``(H, W, 3)`` uint8 RGB.
        long_side: target length in pixels of the longer side.
        multiple: the padded width and height are multiples of this (32 for the encoder).
        mean, std: per-channel normalisation of ``image / 255``.

    Returns:
        :class:`PreparedImage` with ``tensor`` ``(3, Hp, Wp)``. Resizing uses ``INTER_AREA``
        when shrinking and ``INTER_LINEAR`` when enlarging; both follow the pixel-centre
        convention of :mod:`wildcam.camera`.
    """
    layout, resized = resize_for_network(image, long_side, multiple)
    return normalise_resized(layout, resized, mean=mean, std=std)


def resize_for_network(image: np.ndarray, long_side: int = 320, multiple: int = 32) -> tuple[ImageLayout, np.ndarray]:
    """The first half of :func:`prepare_image`: ``(layout, resized)``, the photo resized with
    its aspect kept (``(h_r, w_r, 3)`` uint8, the image itself when no resize is needed). Small
    enough to pass between processes; :func:`normalise_resized` finishes the job."""
    image = np.asarray(image)
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        raise ValueError(f"image must be (H, W, 3) uint8 RGB, got {image.dtype} array of shape {image.shape}")
    h, w = image.shape[:2]
    layout = image_layout(w, h, long_side, multiple)
    wr, hr = layout.resized_size
    interp = cv2.INTER_AREA if wr < w or hr < h else cv2.INTER_LINEAR
    resized = image if (wr, hr) == (w, h) else cv2.resize(image, (wr, hr), interpolation=interp)
    return layout, resized


def turned_for_network(
    layout: ImageLayout, resized: np.ndarray, multiple: int = 32
) -> tuple[ImageLayout, np.ndarray]:
    """:func:`resize_for_network`'s ``(layout, resized)`` for the photo turned by 90 degrees
    (counter-clockwise, ``np.rot90``): the resized image turned, its layout that of the turned
    photo (sizes swapped, the same per-axis factors, padded to ``multiple``), so the network's
    cell-to-pixel map refers to the turned photo's pixels exactly."""
    (w, h), (wr, hr) = layout.original_size, layout.resized_size
    if resized.shape[:2] != (hr, wr):
        raise ValueError(f"resized image is {resized.shape[1]}x{resized.shape[0]}, the layout says {wr}x{hr}")
    padded = (_padded(hr, multiple), _padded(wr, multiple))
    return ImageLayout((h, w), (hr, wr), padded), np.ascontiguousarray(np.rot90(resized))


def normalise_resized(
    layout: ImageLayout,
    resized: np.ndarray,
    *,
    mean: Sequence[float] = IMAGENET_MEAN,
    std: Sequence[float] = IMAGENET_STD,
) -> PreparedImage:
    """The second half of :func:`prepare_image`: normalise ``resized`` (from
    :func:`resize_for_network`, uint8) and pad it bottom/right to ``layout.padded_size``
    (:func:`normalised_batch` of the one image, on the CPU)."""
    tensor = normalised_batch([(layout, resized)], mean=mean, std=std)[0].contiguous()
    return PreparedImage(layout.original_size, layout.resized_size, layout.padded_size, tensor)


def normalised_batch(
    resized: Sequence[tuple[ImageLayout, np.ndarray]],
    device: str | torch.device = "cpu",
    *,
    mean: Sequence[float] = IMAGENET_MEAN,
    std: Sequence[float] = IMAGENET_STD,
) -> torch.Tensor:
    """The network input of images resized for it (:func:`resize_for_network`'s ``(layout,
    resized)``, one padded size): ``(B, 3, Hp, Wp)`` float32 on ``device`` in channels-last
    memory, each image normalised and padded as :func:`normalise_resized` does (the same values).

    The uint8 pixels travel to ``device`` and are normalised there, so a GPU host's process that
    feeds the network does none of that work on its CPU. Stored ``(B, Hp, Wp, 3)``, the canvas
    seen as ``(B, 3, Hp, Wp)`` is channels-last already: no copy to reorder it.
    """
    if not resized:
        raise ValueError("need at least one resized image")
    sizes = {layout.padded_size for layout, _ in resized}
    if len(sizes) != 1:
        raise ValueError(f"resized images must share one padded size to be batched, got {sorted(sizes)}")
    (wp, hp), = sizes
    canvas = np.zeros((len(resized), hp, wp, 3), dtype=np.uint8)
    for i, (layout, pixels) in enumerate(resized):
        wr, hr = layout.resized_size
        if pixels.shape != (hr, wr, 3) or pixels.dtype != np.uint8:
            raise ValueError(f"resized image is a {pixels.dtype} array of shape {pixels.shape}, the layout says "
                             f"{wr}x{hr} uint8 RGB")
        canvas[i, :hr, :wr] = pixels
    batch = torch.from_numpy(canvas).to(device).permute(0, 3, 1, 2).float()
    mean_t = torch.tensor(mean, dtype=torch.float32, device=batch.device).reshape(1, 3, 1, 1)
    std_t = torch.tensor(std, dtype=torch.float32, device=batch.device).reshape(1, 3, 1, 1)
    batch = (batch / 255.0 - mean_t) / std_t
    for i, (layout, _) in enumerate(resized):  # zeros in the padding, after normalising
        wr, hr = layout.resized_size
        batch[i, :, hr:, :] = 0.0
        batch[i, :, :, wr:] = 0.0
    return batch


def stack_prepared(prepared: Sequence[PreparedImage]) -> torch.Tensor:
    """Stack prepared images of one padded size into a ``(B, 3, Hp, Wp)`` batch."""
    if not prepared:
        raise ValueError("need at least one prepared image")
    sizes = {p.padded_size for p in prepared}
    if len(sizes) != 1:
        raise ValueError(f"prepared images must share one padded size to be stacked, got {sorted(sizes)}")
    return torch.stack([p.tensor for p in prepared])


def _check_stride(layout: ImageLayout, stride: int) -> None:
    wp, hp = layout.padded_size
    if stride <= 0 or wp % stride or hp % stride:
        raise ValueError(f"padded size {wp}x{hp} is not divisible by stride {stride}")


def output_size(layout: ImageLayout, stride: int) -> tuple[int, int]:
    """``(Wp / stride, Hp / stride)``: the network output grid's size in cells."""
    _check_stride(layout, stride)
    wp, hp = layout.padded_size
    return wp // stride, hp // stride


def valid_output_size(layout: ImageLayout, stride: int) -> tuple[int, int]:
    """``(wo, ho)``: the top-left block of output cells whose centres lie inside the resized image.

    Cell ``j`` is centred on ``(j + 0.5) stride - 0.5``; it counts when that is strictly left of
    the image's right edge ``w_r - 0.5``, i.e. ``(2 j + 1) stride < 2 w_r`` (likewise for rows).
    """
    _check_stride(layout, stride)
    wr, hr = layout.resized_size
    return (2 * wr + stride - 1) // (2 * stride), (2 * hr + stride - 1) // (2 * stride)


def output_grid_transform(layout: ImageLayout, stride: int) -> np.ndarray:
    """3x3 map from original-photo pixels to output-grid cells (``x_cell = T @ x_photo``).

    The composition resize ``(w_r / W, h_r / H)`` -> pad bottom/right (no shift) -> resize
    ``1 / stride``.
    """
    _check_stride(layout, stride)
    sx, sy = layout.scale
    return resize_transform(1.0 / stride, 1.0 / stride) @ resize_transform(sx, sy)


def output_grid_intrinsics(layout: ImageLayout, intr_original: Intrinsics, stride: int) -> Intrinsics:
    """Intrinsics of the stride-``stride`` output grid of a photo with intrinsics ``intr_original``.

    ``incidence_field(result)[i, j]`` is the ray of output cell ``(j, i)``, which the network
    is trained to predict. The result's size is :func:`output_size`.
    """
    if intr_original.size != layout.original_size:
        raise ValueError(f"intrinsics are for a {intr_original.size} image, the layout for {layout.original_size}")
    (wr, hr), (wp, hp) = layout.resized_size, layout.padded_size
    wo, ho = output_size(layout, stride)
    return intr_original.resized(wr, hr).padded(right=wp - wr, bottom=hp - hr).resized(wo, ho)


def intrinsics_to_original(layout: ImageLayout, intr_on_output_grid: Intrinsics, stride: int) -> Intrinsics:
    """Map intrinsics of the output grid back to the original photo: inverse of
    :func:`output_grid_intrinsics`."""
    if intr_on_output_grid.size != output_size(layout, stride):
        raise ValueError(
            f"intrinsics are for a {intr_on_output_grid.size} grid, the stride-{stride} output grid is "
            f"{output_size(layout, stride)}"
        )
    (w, h), (wr, hr) = layout.original_size, layout.resized_size
    inverse = resize_transform(stride * w / wr, stride * h / hr)
    return intr_on_output_grid.transformed(inverse, w, h)

"""Training data: views rendered from panoramas, calibrated-image sources and augmentations.

* :mod:`wildcam.data.panorama` -- :func:`render_view`: a perspective view of an equirectangular
  panorama (exact K by construction);
* :mod:`wildcam.data.panorama_views` -- :func:`sample_view_params`, :class:`PanoramaViews`: which
  views to render (FoV 25-120 degrees), as a dataset;
* :mod:`wildcam.data.augment` -- K-consistent resize / crop / flip and photometric jitter;
* :mod:`wildcam.data.datasets` -- readers (manifest, COLMAP, KITTI, CSV/JSON),
  :class:`CalibratedImages`, :func:`load_shared_sources`.
"""

from .augment import (
    AugmentConfig,
    PhotometricConfig,
    augment_image,
    hflip,
    photometric_jitter,
    random_hflip,
    random_resize_crop,
    resize_long_side,
    resize_to,
    train_resize_crop,
)
from .datasets import (
    CalibratedImages,
    ImageRecord,
    load_image,
    load_shared_sources,
    read_colmap,
    read_colmap_cameras,
    read_dataset,
    read_kitti,
    read_manifest,
    read_table,
)
from .panorama import Equirect, load_equirect, render_view, render_view_float, rotation_from_ypr
from .panorama_views import PanoramaViews, ViewConfig, ViewSpec, panorama_paths, sample_view_params

__all__ = [
    "AugmentConfig",
    "CalibratedImages",
    "Equirect",
    "ImageRecord",
    "PanoramaViews",
    "PhotometricConfig",
    "ViewConfig",
    "ViewSpec",
    "augment_image",
    "hflip",
    "load_equirect",
    "load_image",
    "load_shared_sources",
    "panorama_paths",
    "photometric_jitter",
    "random_hflip",
    "random_resize_crop",
    "read_colmap",
    "read_colmap_cameras",
    "read_dataset",
    "read_kitti",
    "read_manifest",
    "read_table",
    "render_view",
    "render_view_float",
    "resize_long_side",
    "resize_to",
    "rotation_from_ypr",
    "sample_view_params",
    "train_resize_crop",
]

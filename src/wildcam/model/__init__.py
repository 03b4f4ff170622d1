"""The network: EfficientNet-Lite0 encoder, incidence-field decoder, and input preparation.

>>> import numpy as np
>>> from wildcam.model import IncidenceNet, prepare_image, stack_prepared
>>> net = IncidenceNet(pretrained=False).eval()
>>> batch = stack_prepared([prepare_image(np.zeros((480, 640, 3), np.uint8), long_side=128)])
>>> net(batch).shape  # (B, 3, Hp / 4, Wp / 4) unit rays
torch.Size([1, 3, 24, 32])
"""

from .efficientnet_lite import EfficientNetLite0, imagenet_state_dict, load_imagenet_weights
from .inference import fold_batchnorm
from .network import IncidenceNet, default_conf, tangents_to_rays
from .preprocess import (
    IMAGENET_MEAN,
    IMAGENET_STD,
    ImageLayout,
    PreparedImage,
    image_layout,
    intrinsics_to_original,
    output_grid_intrinsics,
    output_grid_transform,
    output_size,
    prepare_image,
    stack_prepared,
    valid_output_size,
)

__all__ = [
    "EfficientNetLite0",
    "imagenet_state_dict",
    "load_imagenet_weights",
    "fold_batchnorm",
    "IncidenceNet",
    "default_conf",
    "tangents_to_rays",
    "IMAGENET_MEAN",
    "IMAGENET_STD",
    "ImageLayout",
    "PreparedImage",
    "image_layout",
    "prepare_image",
    "stack_prepared",
    "output_size",
    "valid_output_size",
    "output_grid_transform",
    "output_grid_intrinsics",
    "intrinsics_to_original",
]

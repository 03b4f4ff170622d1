"""An inference copy of a trained network with its batch norms folded into the convolutions.

In eval mode a ``BatchNorm2d`` is an affine map per channel, ``y = g (x - m) / sqrt(v + eps) + b``,
so one that directly follows a ``Conv2d`` can be folded into that conv's weights and bias
(``torch.nn.utils.fusion.fuse_conv_bn_eval``). Every conv-then-norm of wildcam's modules is
registered as two neighbouring children of one parent, in that order, and applied as
``bn(conv(x))`` (the encoder's stem, head and MBConv blocks, the decoder's ``_ConvBNReLU``), so
:func:`fold_batchnorm` folds each such pair; ``tests/test_model.py`` checks that the folded
network computes the same field. Measured on the 2-core CPU at a long side of 320 (the sample
photo, 640x480): the network 49-53 -> 37-38 ms, the tangents within 1.1e-6 of the original's.
"""

from __future__ import annotations

import copy
from typing import TypeVar

import torch
from torch import nn
from torch.nn.utils.fusion import fuse_conv_bn_eval

__all__ = ["fold_batchnorm"]

Network = TypeVar("Network", bound=nn.Module)


def fold_batchnorm(network: Network) -> Network:
    """A copy of ``network`` in eval mode (channels-last) with each ``BatchNorm2d`` that is the
    next sibling of a ``Conv2d`` folded into it and replaced by ``nn.Identity``. ``network`` is
    left as it is. The copy is for inference only: training it would train no batch norms."""
    folded = copy.deepcopy(network).eval()
    for parent in folded.modules():
        names = list(parent._modules)
        for first, second in zip(names, names[1:], strict=False):
            conv, norm = parent._modules[first], parent._modules[second]
            if isinstance(conv, nn.Conv2d) and isinstance(norm, nn.BatchNorm2d):
                parent._modules[first] = fuse_conv_bn_eval(conv, norm)
                parent._modules[second] = nn.Identity()
    return folded.to(memory_format=torch.channels_last)

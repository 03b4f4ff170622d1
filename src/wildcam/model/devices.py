"""Whether this torch build can run on a device a user names (``cpu``, ``cuda``, ``cuda:N``)."""

from __future__ import annotations

import torch

__all__ = ["cuda_unavailable"]


def cuda_unavailable(device: str) -> str | None:
    """Why ``device`` cannot be used here when it names a CUDA device this torch build does not
    see (none at all, or fewer than ``N + 1`` for ``cuda:N``); None otherwise, and for any other
    device.

    >>> cuda_unavailable("cpu") is None
    True
    """
    kind, colon, index = device.partition(":")
    if kind != "cuda":
        return None
    count = torch.cuda.device_count() if torch.cuda.is_available() else 0
    if count == 0:
        return f"this torch build ({torch.__version__}) sees no CUDA device"
    if colon and index.isdigit() and int(index) >= count:
        return f"this machine has {count} CUDA device(s), cuda:0-{count - 1}"
    return None

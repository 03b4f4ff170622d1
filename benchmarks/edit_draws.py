"""How the calibration benchmarks draw the paper's edit for each photo."""

from __future__ import annotations

import zlib


def edit_seed(seed: int, source: str, index: int, independent: bool) -> list[int]:
    """The seed of one photo's edit. By default ``[seed, index]``: photo ``index`` of every
    folder gets the same draw of factors and crop (the design of sessions 1-37, on which the
    card was fitted), so the edits of a run are about ``max_per_source`` draws, not one per photo.
    ``independent`` adds the folder's name (CRC-32), one draw per photo (session 38).

    >>> edit_seed(0, "tum", 3, False), edit_seed(0, "tum", 3, True) != edit_seed(0, "kitti", 3, True)
    ([0, 3], True)
    """
    return [seed, index, zlib.crc32(source.encode())] if independent else [seed, index]

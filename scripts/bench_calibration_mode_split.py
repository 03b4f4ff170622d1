"""``benchmarks/bench_calibration.py`` with the fused focal taken as the median of the
posterior's dominant mode (``fuse_focal(..., split_modes=True)``) instead of the posterior's
median. Measured in session 12, not adopted (``docs/model_history.md``); the arguments are the benchmark's.

    python scripts/bench_calibration_mode_split.py --cache runs/cache12.pkl --no-timing
"""

from __future__ import annotations

import functools
import runpy
import sys
from pathlib import Path

import wildcam.calibrator
import wildcam.field_calibration
import wildcam.fusion


def main() -> None:
    split = functools.partial(wildcam.fusion.fuse_focal, split_modes=True)
    wildcam.field_calibration.fuse_focal = split  # fuse_intrinsics: every photo's fusion
    wildcam.calibrator.fuse_focal = split  # the shared-camera fusion
    sys.argv = ["bench_calibration.py", *sys.argv[1:]]
    runpy.run_path(str(Path(__file__).resolve().parents[1] / "benchmarks" / "bench_calibration.py"),
                   run_name="__main__")


if __name__ == "__main__":
    main()

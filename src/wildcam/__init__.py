"""wildcam: camera intrinsics from one ordinary photo.

The geometry core is imported eagerly (numpy only); the solvers, the calibrator and the metrics
module load on first use (they import torch).

>>> import wildcam
>>> cam = wildcam.Intrinsics.from_fov(60.0, 640, 480)
>>> round(cam.fov_x, 6)
60.0
>>> round(wildcam.solve_1dof(wildcam.incidence_field(cam)).intrinsics.fx, 3) == round(cam.fx, 3)
True
"""

from __future__ import annotations

import importlib
from typing import Any

from .camera import Intrinsics
from .incidence import incidence_field

__version__ = "0.1.0"

_LAZY = {
    "solve_4dof": ("wildcam.solvers", "solve_4dof"),
    "solve_1dof": ("wildcam.solvers", "solve_1dof"),
    "solve_from_depth_normal": ("wildcam.solvers", "solve_from_depth_normal"),
    "CalibrationError": ("wildcam.solvers", "CalibrationError"),
    "Calibrator": ("wildcam.calibrator", "Calibrator"),
    "metrics": ("wildcam.metrics", None),
}

__all__ = ["Intrinsics", "incidence_field", "__version__", *_LAZY]


def __getattr__(name: str) -> Any:
    if name not in _LAZY:
        raise AttributeError(f"module 'wildcam' has no attribute {name!r}")
    module_name, attribute = _LAZY[name]
    module = importlib.import_module(module_name)
    return module if attribute is None else getattr(module, attribute)

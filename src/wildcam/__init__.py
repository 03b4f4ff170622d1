"""wildcam: camera intrinsics from one ordinary photo.

>>> import wildcam
>>> cam = wildcam.Intrinsics.from_fov(60.0, 640, 480)
>>> round(cam.fov_x, 6)
60.0
"""

from .camera import Intrinsics
from .incidence import incidence_field

__version__ = "0.1.0"

__all__ = ["Intrinsics", "incidence_field", "__version__"]

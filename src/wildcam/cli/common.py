"""Helpers shared by the sub-commands: error lines, JSON lines, safe output files."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import Any

__all__ = [
    "EXIT_OK",
    "EXIT_SOME_FAILED",
    "EXIT_USAGE",
    "add_model_options",
    "check_image_output",
    "check_text_output",
    "fail",
    "warn",
    "emit_json",
    "jsonable",
    "parse_K",
]

EXIT_OK = 0
EXIT_SOME_FAILED = 1
EXIT_USAGE = 2


def fail(message: str, code: int = EXIT_USAGE) -> int:
    """Print ``wildcam: error: message`` on stderr and return ``code``."""
    print(f"wildcam: error: {message}", file=sys.stderr, flush=True)
    return code


def warn(message: str) -> None:
    print(f"wildcam: warning: {message}", file=sys.stderr, flush=True)


def jsonable(value: Any) -> Any:
    """Plain-JSON version of numpy scalars/arrays, tuples and non-finite floats (-> None)."""
    if hasattr(value, "tolist"):
        value = value.tolist()
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def emit_json(record: dict[str, Any]) -> None:
    """One JSON object per line on stdout, flushed at once (so nothing printed is lost)."""
    print(json.dumps(jsonable(record)), flush=True)


def parse_K(text: str, option: str) -> tuple[float, float, float, float]:
    """``"fx,fy,cx,cy"`` -> four finite floats with positive focals; ValueError says what is wrong."""
    parts = [part.strip() for part in text.split(",")]
    try:
        values = tuple(float(part) for part in parts)
    except ValueError:
        values = ()
    if len(values) != 4 or not all(math.isfinite(v) for v in values):
        raise ValueError(f"{option} expects four numbers fx,fy,cx,cy in pixels, got {text!r}")
    if values[0] <= 0 or values[1] <= 0:
        raise ValueError(f"{option}: focal lengths must be positive, got fx={values[0]:g}, fy={values[1]:g}")
    return values  # type: ignore[return-value]


def _prior_fov(text: str) -> float:
    """``--prior-fov``'s value: degrees within :data:`~wildcam.fusion.PRIOR_FOV_RANGE` (else
    argparse's usage error)."""
    import argparse

    from ..fusion import PRIOR_FOV_RANGE

    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expects degrees, got {text!r}") from None
    low, high = PRIOR_FOV_RANGE
    if not low <= value <= high:
        raise argparse.ArgumentTypeError(f"must be within {low:g}-{high:g} degrees, got {value:g}")
    return value


def _device(text: str) -> str:
    """``--device``'s value: ``cpu``, ``cuda`` or ``cuda:N``, and CUDA only where this torch build
    sees a GPU (else argparse's usage error, before any photo is read)."""
    import argparse

    kind, colon, index = text.partition(":")
    if kind not in ("cpu", "cuda") or (colon and (kind == "cpu" or not index.isdigit())):
        raise argparse.ArgumentTypeError(f"expects cpu, cuda or cuda:N, got {text!r}")
    from ..model.devices import cuda_unavailable

    problem = cuda_unavailable(text)
    if problem is not None:
        raise argparse.ArgumentTypeError(f"{text}: {problem}")
    return text


def _seed(text: str) -> int:
    """``--seed``'s value: a non-negative integer (numpy's generators take no negative seeds)."""
    import argparse

    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expects a non-negative integer, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"expects a non-negative integer, got {value}")
    return value


def add_model_options(parser: Any, *, long_side: bool = True) -> None:
    """The options every network-using sub-command shares: ``--weights``, ``--device``,
    ``--long-side`` (unless ``long_side=False``), ``--seed`` and ``--prior-fov``."""
    parser.add_argument("--weights", type=Path, help="weights file (default: the shipped model)")
    parser.add_argument("--device", type=_device, default="cpu", help="cpu, cuda or cuda:N (default: cpu)")
    if long_side:
        parser.add_argument("--long-side", type=int, help="network input long side in pixels (default: the model's)")
    parser.add_argument("--seed", type=_seed, default=0, help="seed of the robust solvers (a non-negative integer)")
    parser.add_argument(
        "--prior-fov",
        type=_prior_fov,
        metavar="DEG",
        help="centre of the field-of-view prior across the long side, degrees (default 60, ordinary cameras); "
        "set it when the camera class is known, e.g. 95 for a wide driving or action camera",
    )


def check_image_output(path: Path | None, option: str) -> None:
    """Raise ValueError unless ``path`` can be written as an image (folder exists, known suffix)."""
    if path is None:
        return
    import cv2

    check_text_output(path, option)
    if not cv2.haveImageWriter(str(path)):
        raise ValueError(
            f"{option} {path}: cannot write images with suffix {path.suffix or '(none)'!r} (use .png or .jpg)"
        )


def check_text_output(path: Path | None, option: str) -> None:
    """Raise ValueError unless a file can be written at ``path`` (its folder exists, it is not a
    directory)."""
    if path is None:
        return
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise ValueError(f"{option} {path}: the folder {folder} does not exist")
    if path.is_dir():
        raise ValueError(f"{option} {path}: is a directory")

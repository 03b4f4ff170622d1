"""Sensor crop factors of camera models, for EXIF focal lengths given in millimetres only.

A photo's EXIF ``FocalLength`` is the lens's true focal length in mm. To turn it into pixels one
needs the sensor's size, which EXIF gives only indirectly (``FocalLengthIn35mmFilm``, or
``FocalPlaneXResolution``), and many cameras write neither or a wrong one (Fujifilm's focal-plane
resolution, for one). The *crop factor* of a camera model, the ratio of a 35 mm frame's diagonal
(43.27 mm) to its sensor's, fills the gap: ``f_35mm = f_mm * crop_factor``.

The table ``crop_factors.json`` is built by ``scripts/build_crop_factor_table.py`` from the
camera entries of the lensfun database (as bundled by the PyPI package ``lensfunpy``; lensfun's
data is licensed CC BY-SA 3.0, see the table's ``attribution``). Cameras are looked up by
:func:`camera_key`, a normalised ``maker/model`` that matches the strings cameras write in EXIF
(``"NIKON CORPORATION"`` / ``"NIKON D70s"`` and lensfun's ``"Nikon Corporation"`` /
``"Nikon D70s"`` give one key).

>>> camera_key("NIKON CORPORATION", "NIKON D70s")
'nikon/d70s'
>>> camera_key("Canon", "Canon PowerShot S40")
'canon/powershots40'
"""

from __future__ import annotations

import functools
import json
import re
from importlib import resources
from typing import Any

__all__ = ["MAKER_ALIASES", "camera_key", "crop_factor", "load_table"]

#: first words of EXIF/lensfun maker strings that name one maker under another word
MAKER_ALIASES = {"eastman": "kodak", "minolta": "konica", "asahi": "pentax"}

_NON_ALNUM = re.compile(r"[^0-9a-z]+")


def camera_key(make: str, model: str) -> str:
    """Normalised ``maker/model``: the maker's first word and the model, lower case, without
    spaces or punctuation, the model without a leading maker word. Empty parts give ``""``.
    """
    words = str(make).lower().replace(",", " ").replace(".", " ").split()
    maker = _NON_ALNUM.sub("", words[0]) if words else ""
    maker = MAKER_ALIASES.get(maker, maker)
    model_words = str(model).lower().split()
    first = _NON_ALNUM.sub("", model_words[0]) if model_words else ""
    if first and MAKER_ALIASES.get(first, first) == maker:
        model_words = model_words[1:]
    name = _NON_ALNUM.sub("", "".join(model_words))
    if not maker or not name:
        return ""
    return f"{maker}/{name}"


@functools.cache
def load_table() -> dict[str, Any]:
    """The shipped table: ``{"attribution": str, "source": str, "crop_factors": {key: float}}``."""
    text = resources.files("wildcam").joinpath("crop_factors.json").read_text(encoding="utf-8")
    return json.loads(text)


def crop_factor(make: Any, model: Any) -> float | None:
    """The crop factor of the camera ``make`` / ``model`` (EXIF strings), or None when the table
    does not know it (or either string is missing).

    >>> crop_factor("Canon", "Canon PowerShot S40")  # doctest: +ELLIPSIS
    4.8...
    >>> crop_factor("Acme", "Imaginary 1") is None
    True
    """
    if not make or not model:
        return None
    key = camera_key(str(make), str(model))
    value = load_table()["crop_factors"].get(key) if key else None
    return float(value) if value else None

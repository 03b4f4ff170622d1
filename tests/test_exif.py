"""EXIF focal lengths in mm via the camera model's crop factor (wildcam.crop_factors)."""

from __future__ import annotations

import importlib.util
import json
import math
from pathlib import Path

import pytest

from wildcam.crop_factors import camera_key, crop_factor, load_table
from wildcam.exif import FOCAL_PLANE_TOLERANCE, focal_from_exif
from wildcam.io import load_image

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = REPO.parent / "shared" / "data"

DIAGONAL_35MM = math.hypot(36.0, 24.0)


def test_camera_keys_match_exif_and_lensfun_spellings():
    assert camera_key("NIKON CORPORATION", "NIKON D70s") == camera_key("Nikon Corporation", "Nikon D70s")
    assert camera_key("OLYMPUS IMAGING CORP.", "E-M5") == camera_key("Olympus Imaging Corp.", "E-M5") == "olympus/em5"
    assert camera_key("CASIO COMPUTER CO.,LTD.", "EX-Z750") == "casio/exz750"
    assert camera_key("EASTMAN KODAK COMPANY", "KODAK DX6490 ZOOM DIGITAL CAMERA").startswith("kodak/dx6490")
    assert camera_key("", "D70") == camera_key("Nikon", "") == ""


def test_the_table_is_plausible_and_attributed():
    table = load_table()
    assert "lensfun" in table["attribution"] and "CC BY-SA" in table["attribution"]
    values = list(table["crop_factors"].values())
    assert len(values) > 800
    # medium format (~0.6) to the smallest phone and compact sensors (~8)
    assert all(0.4 < v < 9.0 for v in values)
    assert crop_factor("Canon", "Canon EOS 5D") == pytest.approx(1.0, abs=0.01)
    assert crop_factor("Acme", "Imaginary 1") is None
    assert crop_factor(None, "EOS 5D") is None


def test_focal_in_mm_alone_uses_the_crop_factor():
    # 6.0 mm on a COOLPIX P6000 (crop 4.6): a 27.6 mm equivalent, on the diagonal of the frame
    exif = {"make": "NIKON", "model": "COOLPIX P6000", "focal_length_mm": 6.0}
    focal, method = focal_from_exif(exif, 640, 480)
    assert method == "focal_length_mm+crop_factor"
    assert focal == pytest.approx(6.0 * 4.6 * 800 / DIAGONAL_35MM, rel=1e-3)
    # the 35 mm equivalent, when written, comes first
    assert focal_from_exif({**exif, "focal_length_35mm": 28.0}, 640, 480)[1] == "focal_length_35mm"


def test_a_focal_plane_resolution_that_contradicts_the_camera_model_loses():
    # Canon PowerShot S40 (crop 4.843), 21.3 mm; a focal-plane resolution for another frame (2x)
    base = {"make": "Canon", "model": "Canon PowerShot S40", "focal_length_mm": 21.3125,
            "focal_plane_resolution_unit": 2, "exif_width": 2272, "exif_height": 1704}
    agreeing = focal_from_exif({**base, "focal_plane_x_resolution": 8114.29}, 2272, 1704)
    assert agreeing[1] == "focal_length_mm+focal_plane_resolution"
    assert agreeing[0] == pytest.approx(21.3125 * 8114.29 / 25.4)
    wrong = focal_from_exif({**base, "focal_plane_x_resolution": 8114.29 * (1 + 2 * FOCAL_PLANE_TOLERANCE)},
                            2272, 1704)
    assert wrong[1] == "focal_length_mm+crop_factor"
    assert wrong[0] == pytest.approx(agreeing[0], rel=0.02)


def test_digital_zoom_lengthens_the_mm_routes_only():
    exif = {"make": "NIKON", "model": "COOLPIX P6000", "focal_length_mm": 6.0}
    plain = focal_from_exif(exif, 640, 480)[0]
    assert focal_from_exif({**exif, "digital_zoom_ratio": 2.0}, 640, 480)[0] == pytest.approx(2 * plain)
    assert focal_from_exif({**exif, "digital_zoom_ratio": 0.0}, 640, 480)[0] == pytest.approx(plain)
    f35 = {"focal_length_35mm": 57.0, "digital_zoom_ratio": 1.97}
    assert focal_from_exif(f35, 640, 480)[0] == pytest.approx(57.0 * 800 / DIAGONAL_35MM)


@pytest.mark.skipif(not (SHARED_DATA / "calibrated" / "exif_consumer").is_dir(), reason="needs ../shared/data")
def test_crop_factor_route_agrees_with_the_photos_own_exif():
    # real photos whose EXIF also has a 35 mm equivalent or a focal-plane resolution: without
    # those tags, the crop factor of the camera model gives the same focal within 5 %
    folder = SHARED_DATA / "calibrated" / "exif_consumer"
    manifest = json.loads((folder / "manifest.json").read_text())
    ratios = []
    for name, entry in manifest["images"].items():
        loaded = load_image(folder / name)
        exif = loaded.exif or {}
        if not exif.get("focal_length_mm"):
            continue
        height, width = loaded.pixels.shape[:2]
        stripped = {k: v for k, v in exif.items() if k not in ("focal_length_35mm", "focal_plane_x_resolution")}
        found = focal_from_exif(stripped, width, height)
        if found is not None:
            ratios.append(found[0] / entry["fx"])
    assert len(ratios) >= 8
    assert all(abs(r - 1.0) < 0.05 for r in ratios), ratios


@pytest.mark.skipif(importlib.util.find_spec("lensfunpy") is None, reason="the table's builder needs lensfunpy")
def test_the_shipped_table_is_what_the_builder_writes(tmp_path):
    import subprocess
    import sys

    out = tmp_path / "table.json"
    subprocess.run([sys.executable, str(REPO / "scripts" / "build_crop_factor_table.py"), "-o", str(out)],
                   check=True, capture_output=True)
    assert json.loads(out.read_text()) == load_table()


def _builder():
    spec = importlib.util.spec_from_file_location("build_crop_factor_table",
                                                  REPO / "scripts" / "build_crop_factor_table.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_builder_reads_lensfun_camera_entries(tmp_path):
    (tmp_path / "compact.xml").write_text("""<lensdatabase version="1">
    <camera><maker>Nikon Corporation</maker><maker lang="en">Nikon</maker>
        <model>Nikon D40</model><model lang="en">D40</model><mount>Nikon F AF</mount><cropfactor>1.523</cropfactor>
    </camera>
    <camera><maker>Generic</maker><model>Crop-factor 2.0</model><cropfactor>2.0</cropfactor></camera>
    <camera><maker>Panasonic</maker><model>DMC-LX3</model><cropfactor>4.7</cropfactor></camera>
    <camera><maker>Panasonic</maker><model>DMC-LX3</model><cropfactor>5.3</cropfactor></camera>
    <camera><maker>Sony</maker><model>NEX-3</model><mount>Sony E</mount></camera>
    </lensdatabase>""")
    found = _builder().read_cameras(tmp_path)
    assert found == {"nikon/d40": [1.523] * 4, "panasonic/dmclx3": [4.7, 5.3]}
    out = tmp_path / "table.json"
    import subprocess
    import sys

    run = subprocess.run([sys.executable, str(REPO / "scripts" / "build_crop_factor_table.py"), "--db", str(tmp_path),
                          "--version", "test", "-o", str(out)], check=True, capture_output=True, text=True)
    assert "ambiguous, dropped: panasonic/dmclx3" in run.stdout
    assert json.loads(out.read_text())["crop_factors"] == {"nikon/d40": 1.523}

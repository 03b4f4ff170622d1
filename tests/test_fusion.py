"""Fusion of focal-length evidence and EXIF focal conversion."""

from __future__ import annotations

import math

import pytest

from wildcam.exif import focal_from_exif, intrinsics_from_exif
from wildcam.fusion import FocalEvidence, fuse_focal, prior_evidence, vanishing_point_evidence


def test_single_evidence_is_returned_unchanged():
    fused = fuse_focal([FocalEvidence("prior", 500.0, 0.3)])
    assert fused.focal == pytest.approx(500.0) and fused.sigma == pytest.approx(0.3)
    assert fused.used == ("prior",) and fused.rejected == ()


def test_inverse_variance_mean_in_log_space():
    a, b = FocalEvidence("a", 400.0, 0.1), FocalEvidence("b", 900.0, 0.2)
    fused = fuse_focal([a, b], outlier_sigmas=100)
    expected = math.exp((math.log(400) / 0.01 + math.log(900) / 0.04) / (1 / 0.01 + 1 / 0.04))
    assert fused.focal == pytest.approx(expected)
    assert fused.sigma == pytest.approx(1 / math.sqrt(1 / 0.01 + 1 / 0.04))
    assert fused.evidence["a"]["weight"] == pytest.approx(0.8)


def test_confident_outlier_is_rejected_when_the_rest_agree():
    prior = FocalEvidence("prior", 500.0, 0.35)
    field = FocalEvidence("field", 520.0, 0.05)
    exif = FocalEvidence("exif", 1000.0, 0.08)  # e.g. the EXIF focal of a cropped photo
    fused = fuse_focal([prior, field, exif])
    assert fused.rejected == ("exif",)
    assert fused.focal == pytest.approx(math.exp((math.log(500) / 0.35**2 + math.log(520) / 0.05**2)
                                                 / (1 / 0.35**2 + 1 / 0.05**2)))


def test_prior_alone_is_the_fov60_guess():
    e = prior_evidence(640, 480)
    assert e.focal == pytest.approx(320 / math.tan(math.radians(30)))


def test_low_confidence_vanishing_points_weigh_less_than_the_prior():
    prior = prior_evidence(640, 480)
    weak = vanishing_point_evidence(300.0, confidence=0.05)
    assert weak.sigma > prior.sigma
    fused = fuse_focal([prior, weak], outlier_sigmas=100)
    assert fused.evidence["prior"]["weight"] > 0.5


@pytest.mark.parametrize("bad", [dict(focal=0.0, sigma=0.1), dict(focal=100.0, sigma=0.0),
                                 dict(focal=math.nan, sigma=0.1)])
def test_invalid_evidence_rejected(bad):
    with pytest.raises(ValueError):
        FocalEvidence("x", **bad)


def test_duplicate_names_rejected():
    with pytest.raises(ValueError, match="unique"):
        fuse_focal([FocalEvidence("a", 1.0, 0.1), FocalEvidence("a", 2.0, 0.1)])


def test_exif_35mm_equivalent_on_the_diagonal():
    # 24 mm equivalent on a 4000x3000 image: diagonal 5000 px over 43.27 mm
    focal, method = focal_from_exif({"focal_length_35mm": 24.0}, 4000, 3000)
    assert focal == pytest.approx(24.0 * 5000 / math.hypot(36, 24))
    assert method == "focal_length_35mm"


def test_exif_focal_plane_resolution_scaled_to_displayed_size():
    # 5.0 mm lens, 2000 px per inch on the sensor at 2048x1536; the file was resized to 1024x768
    exif = {"focal_length_mm": 5.0, "focal_plane_x_resolution": 2000.0, "focal_plane_resolution_unit": 2,
            "exif_width": 2048, "exif_height": 1536}
    focal, _ = focal_from_exif(exif, 1024, 768)
    assert focal == pytest.approx(5.0 * 2000 / 25.4 * 0.5)
    intr = intrinsics_from_exif(exif, 1024, 768)
    assert (intr.cx, intr.cy) == (511.5, 383.5)


def test_no_exif_focal():
    assert focal_from_exif({}, 100, 100) is None
    assert intrinsics_from_exif({"make": "x"}, 100, 100) is None

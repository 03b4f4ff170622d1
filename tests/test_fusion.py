"""Fusion of focal-length evidence and EXIF focal conversion."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from wildcam.camera import Intrinsics
from wildcam.exif import exif_describes_frame, focal_from_exif, intrinsics_from_exif
from wildcam.fusion import (
    OUTLIER_DENSITY,
    FocalEvidence,
    FusionSettings,
    dominant_mode,
    exif_evidence,
    field_evidence,
    fuse_focal,
    prior_evidence,
    vanishing_point_evidence,
)


def test_single_evidence_is_returned_unchanged():
    fused = fuse_focal([FocalEvidence("prior", 500.0, 0.3)])
    assert fused.focal == pytest.approx(500.0, rel=1e-4) and fused.sigma == pytest.approx(0.3, rel=1e-3)
    assert fused.used == ("prior",) and fused.rejected == ()


def test_inverse_variance_mean_in_log_space():
    a, b = FocalEvidence("a", 400.0, 0.1), FocalEvidence("b", 900.0, 0.2)
    fused = fuse_focal([a, b])
    expected = math.exp((math.log(400) / 0.01 + math.log(900) / 0.04) / (1 / 0.01 + 1 / 0.04))
    assert fused.focal == pytest.approx(expected, rel=1e-4)
    assert fused.sigma == pytest.approx(1 / math.sqrt(1 / 0.01 + 1 / 0.04), rel=1e-3)
    assert fused.evidence["a"]["weight"] == pytest.approx(0.8)


def test_confident_outlier_is_rejected_when_the_rest_agree():
    prior = FocalEvidence("prior", 500.0, 0.35)
    field = FocalEvidence("field", 520.0, 0.05)
    exif = exif_evidence(1000.0, "35mm")  # e.g. the EXIF focal of a cropped photo
    fused = fuse_focal([prior, field, exif])
    assert fused.rejected == ("exif",) and fused.used == ("prior", "field")
    assert fused.focal == pytest.approx(math.exp((math.log(500) / 0.35**2 + math.log(520) / 0.05**2)
                                                 / (1 / 0.35**2 + 1 / 0.05**2)), rel=1e-3)


def test_prior_alone_is_the_fov60_guess():
    e = prior_evidence(640, 480)
    assert e.focal == pytest.approx(320 / math.tan(math.radians(30)))


def test_vanishing_point_trust_grows_with_confidence_and_is_never_certain():
    trusts = [vanishing_point_evidence(500.0, c).trust for c in (0.01, 0.05, 0.2, 0.9, 1.0)]
    assert trusts == sorted(trusts) and 0 < trusts[0] and trusts[-1] < 1
    assert vanishing_point_evidence(500.0, 1.0, odds_scale=1e6).trust == pytest.approx(0.99)


def test_an_agreeing_cue_is_followed_and_a_distant_doubtful_one_ignored():
    prior, field = prior_evidence(640, 480), field_evidence(600.0, 0.5, 0.3)
    near = vanishing_point_evidence(520.0, confidence=0.3)
    far = vanishing_point_evidence(2500.0, confidence=0.02)
    assert fuse_focal([prior, field, near]).focal == pytest.approx(520.0, rel=0.02)
    fused = fuse_focal([prior, field, far])
    assert fused.rejected == ("vanishing_points",)
    assert fused.focal == pytest.approx(fuse_focal([prior, field]).focal, rel=1e-3)


def _log_posterior(log_f: np.ndarray, evidence: list[FocalEvidence]) -> np.ndarray:
    total = np.zeros_like(log_f)
    for e in evidence:
        z = (log_f - math.log(e.focal)) / e.sigma
        right = e.trust * np.exp(-0.5 * z * z) / (e.sigma * math.sqrt(2 * math.pi))
        if e.tail_sigma is None:
            wrong = OUTLIER_DENSITY
        else:
            zt = (log_f - math.log(e.focal)) / e.tail_sigma
            wrong = np.exp(-0.5 * zt * zt) / (e.tail_sigma * math.sqrt(2 * math.pi))
        total += np.log(np.maximum(right + (1 - e.trust) * wrong, 1e-300))
    return total


pieces = st.lists(
    st.tuples(st.floats(100.0, 3000.0), st.floats(0.03, 0.5), st.floats(0.05, 1.0)), min_size=0, max_size=5
)


@settings(max_examples=60, deadline=None)
@given(pieces, st.sampled_from([0.0, 0.05, 0.3]))
def test_fused_focal_is_the_posterior_median(items, tail):
    evidence = [prior_evidence(640, 480, tail_probability=tail)]
    evidence += [FocalEvidence(f"e{i}", f, s, trust=t) for i, (f, s, t) in enumerate(items)]
    fused = fuse_focal(evidence)
    mu = [math.log(e.focal) for e in evidence]
    grid = np.linspace(min(mu) - 6.0, max(mu) + 6.0, 120001)  # wider and finer than fuse_focal's own
    density = np.exp(_log_posterior(grid, evidence) - _log_posterior(grid, evidence).max())
    below = density[grid < math.log(fused.focal)].sum() / density.sum()
    assert below == pytest.approx(0.5, abs=0.01)


@pytest.mark.parametrize("bad", [dict(focal=0.0, sigma=0.1), dict(focal=100.0, sigma=0.0),
                                 dict(focal=math.nan, sigma=0.1)])
def test_invalid_evidence_rejected(bad):
    with pytest.raises(ValueError):
        FocalEvidence("x", **bad)


def test_a_very_narrow_piece_is_resolved():
    fused = fuse_focal([FocalEvidence("prior", 500.0, 0.35), FocalEvidence("exact", 612.3, 1e-5)])
    assert fused.focal == pytest.approx(612.3, rel=1e-5) and fused.used == ("prior", "exact")


def test_a_proper_piece_is_required():
    with pytest.raises(ValueError, match="proper"):
        fuse_focal([FocalEvidence("vp", 500.0, 0.05, trust=0.5)])
    tailed = FocalEvidence("prior", 500.0, 0.35, trust=0.9, tail_sigma=1.0)
    assert tailed.proper and fuse_focal([tailed]).focal == pytest.approx(500.0, rel=1e-3)


def test_tail_must_be_wider_than_the_piece():
    with pytest.raises(ValueError, match="tail_sigma"):
        FocalEvidence("prior", 500.0, 0.35, trust=0.9, tail_sigma=0.2)


def test_the_prior_tail_lets_a_telephoto_exif_focal_through():
    # a 19-degree shot (1.5 log units from the 60-degree guess): a Gaussian prior explains its
    # correct EXIF focal as wrong; with the heavy tail it is kept and followed
    telephoto = 1904.0
    gaussian = fuse_focal([prior_evidence(640, 480, tail_probability=0.0), exif_evidence(telephoto, "f35")])
    tailed = fuse_focal([prior_evidence(640, 480, tail_probability=0.05), exif_evidence(telephoto, "f35")])
    assert gaussian.rejected == ("exif",)
    assert "exif" in tailed.used and tailed.focal == pytest.approx(telephoto, rel=0.06)  # its sigma is 8 %
    # an ordinary focal is followed either way, and the tail barely moves it
    ordinary = [fuse_focal([prior_evidence(640, 480, tail_probability=t), exif_evidence(600.0, "f35")]).focal
                for t in (0.0, 0.05)]
    assert ordinary[1] == pytest.approx(ordinary[0], rel=0.01)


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


def test_a_doubtful_field_yields_to_distant_evidence_that_agrees():
    # an 18-degree shot: EXIF and vanishing points say so, the field reads it as ordinary
    prior = prior_evidence(640, 480)
    exif = exif_evidence(2071.0, "f35")
    vp = vanishing_point_evidence(2000.0, 0.4, sigma=0.12, odds_scale=2.0)
    believed = fuse_focal([prior, field_evidence(640.0, 0.8, 0.2, trust=1.0), exif, vp])
    doubted = fuse_focal([prior, field_evidence(640.0, 0.8, 0.2, trust=0.5), exif, vp])
    assert believed.rejected == ("exif", "vanishing_points")
    assert doubted.used == ("exif", "vanishing_points") and "field" in doubted.rejected
    assert doubted.focal == pytest.approx(2071.0, rel=0.05)
    # alone against an agreeing prior and field, EXIF is at least no longer ignored
    alone = [fuse_focal([prior, field_evidence(640.0, 0.8, 0.2, trust=t), exif]).focal for t in (1.0, 0.5)]
    assert alone[1] > 1.2 * alone[0]
    # where they agree, the doubt costs nothing
    agree = [fuse_focal([prior, field_evidence(600.0, 0.8, 0.2, trust=t), exif_evidence(620.0, "f35")]).focal
             for t in (1.0, 0.5)]
    assert agree[1] == pytest.approx(agree[0], rel=0.01)


def test_implausible_exif_focals_are_ignored():
    assert focal_from_exif({"focal_length_35mm": 0.5}, 640, 480) is None
    assert focal_from_exif({"focal_length_35mm": 65535.0}, 640, 480) is None
    # the focal-plane route is checked the same way (a 0.05 mm focal on a 5 mm-wide sensor)
    assert focal_from_exif({"focal_length_mm": 0.05, "focal_plane_x_resolution": 128.0,
                            "focal_plane_resolution_unit": 4}, 640, 480) is None
    assert focal_from_exif({"focal_length_35mm": 600.0}, 640, 480) is not None  # a long telephoto


def test_exif_of_the_cameras_own_frame_outweighs_agreeing_content():
    # the 18-degree shot again (exif_consumer's DSCN0010), with its field (~55 degrees) and weak
    # vanishing points: believed as metadata of any frame its EXIF focal loses to the prior and
    # the field, believed as the camera's own frame (EXIF's pixel dimensions are the photo's) it wins
    prior = prior_evidence(640, 480)
    content = [
        field_evidence(623.0, 0.57, 0.2, trust=0.5),
        vanishing_point_evidence(1089.0, 0.031, sigma=0.12, odds_scale=2.0),
    ]
    unknown = fuse_focal([prior, *content, exif_evidence(2071.0, "f35")])
    full_frame = fuse_focal([prior, *content, exif_evidence(2071.0, "f35", full_frame=True)])
    assert "exif" in unknown.rejected
    assert "exif" in full_frame.used and full_frame.focal == pytest.approx(2071.0, rel=0.08)
    # but strong content far from it still overrules placeholder metadata
    strong = [vanishing_point_evidence(600.0, 0.9, sigma=0.04, odds_scale=1.0, name=f"vp{i}") for i in range(2)]
    placeholder = fuse_focal(
        [prior, field_evidence(610.0, 0.8, 0.2), *strong, exif_evidence(2071.0, "f35", full_frame=True)]
    )
    assert "exif" in placeholder.rejected and placeholder.focal == pytest.approx(600.0, rel=0.1)


def test_exif_describes_the_frame_it_recorded():
    recorded = {"exif_width": 4000, "exif_height": 3000}
    assert exif_describes_frame(recorded, 4000, 3000)
    assert exif_describes_frame(recorded, 3000, 4000)  # displayed after an EXIF rotation
    assert exif_describes_frame(recorded, 1024, 769)  # shrunk, one side rounded
    assert not exif_describes_frame(recorded, 4000, 2250)  # cropped to 16:9
    assert not exif_describes_frame({}, 4000, 3000)  # nothing recorded
    assert not exif_describes_frame({"exif_width": "n/a", "exif_height": 3000}, 4000, 3000)
    assert not exif_describes_frame({"exif_width": 0, "exif_height": 0}, 4000, 3000)


def test_the_dominant_mode_of_a_bimodal_posterior():
    """``split_modes`` answers inside the mode of larger mass; the posterior median may fall
    between the modes when one cue contradicts the rest."""
    grid = np.linspace(-6.0, 6.0, 2401)
    two = 0.7 * np.exp(-0.5 * ((grid + 2.5) / 0.8) ** 2) + 0.3 * np.exp(-0.5 * ((grid - 2.5) / 0.3) ** 2)
    mode = dominant_mode(two / two.sum())
    assert grid[mode.start] < -2.5 < grid[mode.stop - 1] < 2.0
    one = np.exp(-0.5 * grid**2)
    assert dominant_mode(one / one.sum()) == slice(0, len(grid))
    prior = prior_evidence(640, 480)
    field = field_evidence(400.0, 0.8, 0.2, trust=0.5)
    vp = vanishing_point_evidence(900.0, 0.09, sigma=0.08, odds_scale=4.0)
    median = fuse_focal([prior, field, vp])
    split = fuse_focal([prior, field, vp], split_modes=True)
    assert 700.0 < median.focal < 850.0  # between the modes, under the vanishing points' peak
    assert split.focal == pytest.approx(900.0, rel=0.05) and split.used == ("prior", "vanishing_points")
    agree = [prior, field_evidence(560.0, 0.8, 0.2), vanishing_point_evidence(580.0, 0.9, sigma=0.05)]
    assert fuse_focal(agree, split_modes=True).focal == fuse_focal(agree).focal  # unimodal: the same


def test_log_evidence_is_the_integral_of_the_product_of_the_pieces():
    """Two Gaussians in log f integrate to a Gaussian of their distance (sigmas added in
    quadrature); a doubtful piece adds its flat share."""
    prior, vp = FocalEvidence("prior", 500.0, 0.35), FocalEvidence("vp", 600.0, 0.04, trust=0.9)
    s, d = math.hypot(0.35, 0.04), math.log(600.0 / 500.0)
    gauss = math.exp(-0.5 * (d / s) ** 2) / (s * math.sqrt(2 * math.pi))
    expected = math.log(0.9 * gauss + 0.1 * OUTLIER_DENSITY)
    assert fuse_focal([prior, vp]).log_evidence == pytest.approx(expected, abs=1e-4)
    near, far = FocalEvidence("prior", 600.0, 0.35), FocalEvidence("prior", 1200.0, 0.35)
    assert fuse_focal([near, vp]).log_evidence > fuse_focal([far, vp]).log_evidence  # the better prior wins


def test_the_prior_can_be_centred_on_a_known_camera_class():
    wide = FusionSettings(prior_fov=95.0)
    assert wide.prior(640, 480).focal == pytest.approx(Intrinsics.from_fov(95.0, 640, 480).fx)
    assert FusionSettings().prior(640, 480).focal == pytest.approx(Intrinsics.from_fov(60.0, 640, 480).fx)
    assert FusionSettings.from_card({"prior_fov": 95.0, "field_sigma": 0.2}).prior_fov == 95.0
    for bad in (0.5, 171.0, float("nan")):
        with pytest.raises(ValueError, match="1-170 degrees"):
            FusionSettings(prior_fov=bad)

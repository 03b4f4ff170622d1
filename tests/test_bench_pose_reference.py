"""``benchmarks/bench_pose_reference.py``: its frames and pairs (the poses need the network and
are measured by the benchmark itself)."""

from __future__ import annotations

import sys
from types import SimpleNamespace

import pytest
from conftest import REPO, SHARED_DATA

sys.path.insert(0, str(REPO / "benchmarks"))
bench = pytest.importorskip("bench_pose_reference")

TUM = SHARED_DATA / "calibrated" / "tum_fr3_long_office"


@pytest.mark.skipif(not (TUM / "manifest.json").is_file(), reason="shared data not available")
def test_frames_come_in_time_order_with_their_calibration():
    frames = bench.load_frames(TUM)
    names = [f.name for f in frames]
    assert names == sorted(names) and len(frames) >= 10
    assert all(f.K.fx > 0 and f.K.size == (640, 480) for f in frames)
    assert [f.index for f in frames] == list(range(len(frames)))


def test_pairs_join_frames_at_their_gaps_and_are_thinned_evenly():
    frames = [SimpleNamespace(scene="video", index=i) for i in range(10)]  # stand-ins: their order only
    pairs = bench.make_pairs(frames, [1, 3], max_pairs=100)
    assert len(pairs) == 9 + 7 and all(b.index - a.index in (1, 3) for a, b in pairs)
    thinned = bench.make_pairs(frames, [1, 3], max_pairs=5)
    assert len(thinned) == 5 and thinned[0] == pairs[0] and thinned[-1] == pairs[-1]


def test_every_source_has_gaps_and_the_rows_start_with_the_floor():
    assert bench.ROWS[0] == "true K" and "wildcam pose" in bench.ROWS and "FoV-60 K" in bench.ROWS
    assert all(gaps and min(gaps) >= 1 for gaps in bench.SOURCES.values())

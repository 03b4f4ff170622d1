"""Shared fixtures and helpers for the tests."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = REPO.parent / "shared" / "data"
SHIPPED_WEIGHTS = REPO / "src" / "wildcam" / "weights" / "incidence_lite0.pt"


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(1234)


@pytest.fixture(scope="module")
def shipped_weights() -> Path:
    """The shipped model, or skip (it is built by training)."""
    if not SHIPPED_WEIGHTS.is_file():
        pytest.skip("the shipped weights src/wildcam/weights/incidence_lite0.pt are not built yet")
    return SHIPPED_WEIGHTS


def faint_noise(height: int, width: int, seed: int = 0, base: int = 0) -> np.ndarray:
    """An ``(height, width, 3)`` uint8 stand-in photo for a network that ignores its input: grey
    levels ``base`` to ``base + 8``, random, so it is not blank (:mod:`wildcam.content`) but shows
    no lines, bars or resampling trace either."""
    noise = np.random.default_rng(seed).integers(0, 9, (height, width, 1))
    return np.repeat(base + noise, 3, axis=2).astype(np.uint8)

"""Fixtures for the eval tests."""

from __future__ import annotations

import pytest
from eval_helpers import GT_PATH

from uavpose.eval.trajectory import read_tum
from uavpose.io.trajectory import Trajectory


@pytest.fixture(scope="session")
def euroc_gt() -> Trajectory:
    if not GT_PATH.exists():
        pytest.skip(f"real data absent: {GT_PATH}")
    return read_tum(GT_PATH)



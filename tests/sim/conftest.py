"""Shared simulations (module-scoped: each takes ~0.5 s)."""

from __future__ import annotations

import pytest

from uavpose.sim.scenarios import simulate


@pytest.fixture(scope="session")
def paper0():
    return simulate("paper-outdoor", 0)


@pytest.fixture(scope="session")
def paper0_clean():
    return simulate("paper-outdoor", 0, noise_free=True)

"""Shared fixtures: a small generated suite (one scenario of each of the 14 types), so that
the tests need no cached data and run on a fresh clone."""

import gapsim
import pytest


@pytest.fixture(scope="session")
def suite() -> gapsim.Suite:
    return gapsim.generate_suite("synth-test14-random", seed=0, per_type=1)

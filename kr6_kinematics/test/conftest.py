"""Shared fixtures of the kinematics tests."""

from __future__ import annotations

import numpy as np
import pytest

from kr6_description import default_model
from kr6_kinematics.kinematics import Kinematics


@pytest.fixture(scope="session")
def kin() -> Kinematics:
    """The KR 6-2 kinematics with the default tool."""
    return Kinematics()


@pytest.fixture(scope="session")
def random_q():
    """``random_q(n, seed)``: n seeded configurations (n, 6) uniform within the limits."""
    model = default_model()

    def draw(n: int, seed: int) -> np.ndarray:
        return np.random.default_rng(seed).uniform(model.q_min, model.q_max, size=(n, 6))
    return draw

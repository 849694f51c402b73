"""Fixtures of the system tests: each test on its own private DDS domain."""

from __future__ import annotations

import os

import pytest

from kr6_system_tests.harness import ros_test_session


@pytest.fixture(autouse=True, scope="session")
def _dds_on_this_host():
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    yield


@pytest.fixture
def ros(tmp_path):
    with ros_test_session(tmp_path / "logs") as session:
        yield session

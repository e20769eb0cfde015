"""Shared pytest fixtures: the recorded reference path (skips without ../shared), the built-in
exercise, and the hardware marker."""
from __future__ import annotations

from pathlib import Path

import pytest

from reference_paths import builtin_exercise, skip_without_recorded_path, sweep_trajectory


@pytest.fixture(scope="session")
def reference_csv() -> Path:
    """The recorded reference path CSV (tests that are about that recording); skips without it."""
    return skip_without_recorded_path()


@pytest.fixture(scope="session")
def exercise():
    """The built-in exercise (reference_paths.builtin_exercise): the path of every test that needs
    the study's own reference, so they run on a fresh clone."""
    return builtin_exercise()


@pytest.fixture(scope="session")
def sweep_path():
    """One clean pass of the built-in exercise's sweep (reference_paths.sweep_trajectory)."""
    return sweep_trajectory()


def pytest_addoption(parser):
    parser.addoption("--robot-ip", default=None, help="IP address of a real UR robot for hardware tests")


def pytest_collection_modifyitems(config, items):
    if config.getoption("--robot-ip"):
        return
    skip = pytest.mark.skip(reason="needs a real robot: pass --robot-ip IP")
    for item in items:
        if item.get_closest_marker("hardware") is not None:  # the marker, not any keyword: a checkout
            # in a folder named "hardware" made every test's keywords contain it
            item.add_marker(skip)


@pytest.fixture
def robot_ip(request) -> str:
    return request.config.getoption("--robot-ip")

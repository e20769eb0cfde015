"""Shared pytest fixtures: the shared data folder and the hardware marker."""
from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


def shared_dir() -> Path:
    """The project's shared folder (`<repo>/../shared`, or $RGC_SHARED_DIR)."""
    return Path(os.environ.get("RGC_SHARED_DIR", REPO.parent / "shared"))


@pytest.fixture(scope="session")
def shared() -> Path:
    path = shared_dir()
    if not (path / "data" / "reference_path.csv").is_file():
        pytest.fail(f"shared data folder not found at {path} (set RGC_SHARED_DIR)")
    return path


@pytest.fixture(scope="session")
def reference_csv(shared: Path) -> Path:
    return shared / "data" / "reference_path.csv"


def pytest_addoption(parser):
    parser.addoption("--robot-ip", default=None, help="IP address of a real UR robot for hardware tests")


def pytest_collection_modifyitems(config, items):
    if config.getoption("--robot-ip"):
        return
    skip = pytest.mark.skip(reason="needs a real robot: pass --robot-ip IP")
    for item in items:
        if "hardware" in item.keywords:
            item.add_marker(skip)


@pytest.fixture
def robot_ip(request) -> str:
    return request.config.getoption("--robot-ip")

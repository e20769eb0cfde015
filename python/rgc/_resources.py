"""Where rgc's packaged data files are.

The URDFs ship inside the wheel as ``rgc/urdf/*.urdf``. In a developer build (PYTHONPATH=python:
build/<dir>/python) they sit beside the compiled module in ``build/<dir>/python/rgc/urdf``; the
package ``__path__`` lists both places, so both are searched, the installed package first.
"""
from __future__ import annotations

import importlib.resources
from pathlib import Path

import rgc


def _package_dirs() -> list[Path]:
    dirs = [Path(str(importlib.resources.files("rgc")))]
    dirs += [Path(p) for p in rgc.__path__ if Path(p) not in dirs]
    return dirs


def urdf_path(name: str) -> str:
    """Absolute path of a packaged URDF, e.g. ``urdf_path("ur5e.urdf")``."""
    for d in _package_dirs():
        candidate = d / "urdf" / name
        if candidate.is_file():
            return str(candidate)
    searched = ", ".join(str(d / "urdf") for d in _package_dirs())
    raise rgc.UrdfError(f"packaged URDF {name!r} not found (searched {searched}); is rgc installed?")

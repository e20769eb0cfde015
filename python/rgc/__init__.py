"""rgc: a robot guidance controller.

A UR5/UR5e arm guides a person's arm along an exercise path and speaks to them while it does,
adapting how hard it pushes and what it says to their estimated physical and verbal compliance.
The C++ core lives in :mod:`rgc._core`; its names are re-exported here.
"""
from __future__ import annotations

import pkgutil

# A developer build places _core in build/<dir>/python/rgc/; extend_path adds that folder to this
# package's search path when build/<dir>/python is on sys.path (docs/developing.md).
__path__ = pkgutil.extend_path(__path__, __name__)

from . import _core  # noqa: E402
from ._core import *  # noqa: E402,F401,F403
from ._core import ConfigError, Error, InvalidArgument, RealtimeError, RobotModel, UrdfError  # noqa: E402,F401

__version__ = "0.1.0"

"""rgc.study: the paper's two studies (Sec. 2.2) run on simulated participants.

* :mod:`rgc.study.config`   the study config (TOML), validated, defaults filled in;
* :mod:`rgc.study.protocol` cells, counterbalanced order, trial ids and seeds;
* :mod:`rgc.study.runner`   parallel, resumable execution of every trial, then the analysis;
* :mod:`rgc.study.cli`      ``rgc-study run | trial | analyze | report | bench``.

docs/study.md is the user's guide.
"""
from __future__ import annotations

from .config import ALL_CONDITIONS, PAPER_CONDITIONS, load, resolve  # noqa: F401
from .protocol import TrialSpec, build_trials  # noqa: F401
from .runner import run_study  # noqa: F401

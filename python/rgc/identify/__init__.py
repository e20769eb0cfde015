"""System identification of rgc's controller parameters from demonstration recordings (App. A).

A data set is a folder with ``manifest.csv`` and one CSV per trial (see ``docs/identify.md``).
:func:`identify` runs every fit of Appendix A and returns an :class:`IdentificationResult`;
:func:`write_params` writes it as a controller parameter TOML that
``rgc.config.load_controller_params`` loads directly. :mod:`rgc.identify.synthetic` generates
recordings from known parameters.
"""
from __future__ import annotations

from .data import CONDITIONS, DataError, Dataset, Trial, load_dataset
from .pipeline import IdentificationOptions, IdentificationResult, identify, params_dict, write_params

__all__ = [
    "CONDITIONS",
    "DataError",
    "Dataset",
    "IdentificationOptions",
    "IdentificationResult",
    "Trial",
    "identify",
    "load_dataset",
    "params_dict",
    "write_params",
]

"""Reading and validating an identification data set (format: ``docs/identify.md``).

A data set is a folder with ``manifest.csv`` (columns ``file, condition``) and one CSV per trial
with columns ``t, x, y, z, fx, fy, fz`` (SI units: [s], [m], [N]; base frame) and, for the
annotated ``combined`` trials, ``P, V`` (0/1 self-reported compliance per sample). Every problem
is a :class:`DataError` naming the file and the row.
"""
from __future__ import annotations

import csv
import math
import os
from dataclasses import dataclass, field

import numpy as np

import rgc

#: Trial conditions of the observational study (App. A, "Conditions").
CONDITIONS = ("reference", "physical_only", "verbal_only", "combined")
#: Columns every trial must have.
REQUIRED_COLUMNS = ("t", "x", "y", "z", "fx", "fy", "fz")
#: Annotation columns (required in ``combined`` trials, optional elsewhere).
ANNOTATION_COLUMNS = ("P", "V")
MANIFEST_COLUMNS = ("file", "condition")


class DataError(rgc.Error):
    """A malformed identification data set; the message names the file and the row."""


@dataclass
class Trial:
    """One recorded trial, validated.

    ``t`` (N,) [s] strictly increasing; ``x`` (N, 3) [m] and ``force`` (N, 3) [N] in the base
    frame; ``P``, ``V`` (N,) int 0/1 or None when the trial is not annotated.
    """

    path: str
    condition: str
    t: np.ndarray
    x: np.ndarray
    force: np.ndarray
    P: np.ndarray | None = None
    V: np.ndarray | None = None

    @property
    def name(self) -> str:
        return os.path.basename(self.path)

    @property
    def annotated(self) -> bool:
        return self.P is not None and self.V is not None


@dataclass
class Dataset:
    """All trials of a data set folder, grouped by condition."""

    root: str
    trials: list[Trial] = field(default_factory=list)

    def of(self, condition: str) -> list[Trial]:
        """The trials of one condition, in manifest order."""
        return [tr for tr in self.trials if tr.condition == condition]


def _where(path: str, row: int) -> str:
    # row: 1-based data row; the header is line 1 of the file, so data row r is line r + 1.
    return f"{path}: row {row} (line {row + 1})"



def _number_cell(row: list[str], i: int, name: str, path, r: int) -> tuple[float, str]:
    """The cell of column `name` (index i) in CSV row r as a float, and its text."""
    cell = row[i].strip() if i < len(row) else ""
    try:
        return float(cell), cell
    except ValueError:
        raise DataError(f"{_where(path, r)}: column {name}: not a number: {cell!r}") from None

def read_trial(path: str, condition: str, require_annotation: bool | None = None) -> Trial:
    """Read and validate one trial CSV. ``require_annotation`` defaults to ``condition ==
    'combined'``. \\raises DataError naming the file and row at fault."""
    if condition not in CONDITIONS:
        raise DataError(f"{path}: unknown condition {condition!r} (expected one of {', '.join(CONDITIONS)})")
    if require_annotation is None:
        require_annotation = condition == "combined"
    if not os.path.isfile(path):
        raise DataError(f"{path}: trial file not found")
    with open(path, newline="") as fh:
        reader = csv.reader(fh)
        try:
            header = next(reader)
        except StopIteration:
            raise DataError(f"{path}: empty file (no header row)") from None
        header = [h.strip() for h in header]
        index = {name: i for i, name in enumerate(header)}
        missing = [c for c in REQUIRED_COLUMNS if c not in index]
        if missing:
            raise DataError(f"{path}: row 0 (line 1, header): missing column(s) {', '.join(missing)}")
        has_pv = [c in index for c in ANNOTATION_COLUMNS]
        if require_annotation and not all(has_pv):
            absent = [c for c, h in zip(ANNOTATION_COLUMNS, has_pv) if not h]
            raise DataError(f"{path}: row 0 (line 1, header): missing annotation column(s) "
                            f"{', '.join(absent)} required in {condition} trials")
        annotated = all(has_pv)
        numeric = list(REQUIRED_COLUMNS)
        rows: list[list[float]] = []
        labels: list[tuple[int, int]] = []
        for r, row in enumerate(reader, start=1):
            if not row or all(not cell.strip() for cell in row):
                continue  # tolerate blank lines (e.g. a trailing newline)
            values = []
            for name in numeric:
                v, cell = _number_cell(row, index[name], name, path, r)
                if not math.isfinite(v):
                    raise DataError(f"{_where(path, r)}: column {name}: {cell} is not finite (NaN/inf)")
                values.append(v)
            if rows and not values[0] > rows[-1][0]:
                raise DataError(f"{_where(path, r)}: time t = {values[0]!r} does not increase "
                                f"(previous t = {rows[-1][0]!r}); time must be strictly increasing")
            rows.append(values)
            if annotated:
                pv = []
                for name in ANNOTATION_COLUMNS:
                    v, cell = _number_cell(row, index[name], name, path, r)
                    if v not in (0.0, 1.0):
                        raise DataError(f"{_where(path, r)}: column {name}: {cell!r} is not 0 or 1")
                    pv.append(int(v))
                labels.append((pv[0], pv[1]))
    if len(rows) < 2:
        raise DataError(f"{path}: only {len(rows)} data row(s); a trial needs at least 2")
    data = np.asarray(rows, dtype=float)
    trial = Trial(path=path, condition=condition, t=data[:, 0], x=data[:, 1:4], force=data[:, 4:7])
    if annotated:
        pv = np.asarray(labels, dtype=int)
        trial.P, trial.V = pv[:, 0], pv[:, 1]
    return trial


def load_dataset(root: str) -> Dataset:
    """Read ``root/manifest.csv`` and every trial it lists. \\raises DataError."""
    manifest = os.path.join(root, "manifest.csv")
    if not os.path.isdir(root):
        raise DataError(f"{root}: data set folder not found")
    if not os.path.isfile(manifest):
        raise DataError(f"{manifest}: manifest not found")
    dataset = Dataset(root=root)
    with open(manifest, newline="") as fh:
        reader = csv.reader(fh)
        try:
            header = [h.strip() for h in next(reader)]
        except StopIteration:
            raise DataError(f"{manifest}: empty manifest (no header row)") from None
        missing = [c for c in MANIFEST_COLUMNS if c not in header]
        if missing:
            raise DataError(f"{manifest}: row 0 (line 1, header): missing column(s) {', '.join(missing)}")
        fi, ci = header.index("file"), header.index("condition")
        for r, row in enumerate(reader, start=1):
            if not row or all(not cell.strip() for cell in row):
                continue
            file = row[fi].strip() if fi < len(row) else ""
            condition = row[ci].strip() if ci < len(row) else ""
            if not file:
                raise DataError(f"{_where(manifest, r)}: empty file name")
            if condition not in CONDITIONS:
                raise DataError(f"{_where(manifest, r)}: unknown condition {condition!r} for {file} "
                                f"(expected one of {', '.join(CONDITIONS)})")
            path = file if os.path.isabs(file) else os.path.join(root, file)
            if not os.path.isfile(path):
                raise DataError(f"{_where(manifest, r)}: trial file {file} not found ({path})")
            dataset.trials.append(read_trial(path, condition))
    if not dataset.trials:
        raise DataError(f"{manifest}: lists no trials")
    return dataset


def write_trial(path: str, t, x, force, P=None, V=None) -> None:
    """Write one trial CSV in the format :func:`read_trial` reads (used by the generator)."""
    t = np.asarray(t, float)
    x = np.asarray(x, float)
    force = np.asarray(force, float)
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        header = list(REQUIRED_COLUMNS) + (list(ANNOTATION_COLUMNS) if P is not None else [])
        w.writerow(header)
        for k in range(len(t)):
            row = [repr(float(t[k]))] + [f"{v:.9g}" for v in x[k]] + [f"{v:.6g}" for v in force[k]]
            if P is not None:
                row += [int(P[k]), int(V[k])]
            w.writerow(row)


def write_manifest(root: str, entries: list[tuple[str, str]]) -> None:
    """Write ``root/manifest.csv`` from (file, condition) pairs."""
    with open(os.path.join(root, "manifest.csv"), "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(MANIFEST_COLUMNS)
        for file, condition in entries:
            w.writerow([file, condition])

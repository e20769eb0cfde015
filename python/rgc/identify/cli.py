"""``rgc-study identify DIR --out F.toml [--figures DIR] [--features ...]`` (App. A).

User mistakes raise ``rgc.Error`` (one line on stderr, exit 2 in ``rgc.cli.main``); not
``rgc.cli.UsageError``, whose class differs from the one ``main`` catches when the CLI runs as
``python -m rgc.cli`` (the module is then ``__main__``)."""
from __future__ import annotations

import argparse
import os
import sys


import rgc


def register(subparsers) -> None:
    """Add the ``identify`` subcommand."""
    p = subparsers.add_parser(
        "identify", help="fit the controller's parameters from demonstration recordings (App. A)",
        description="Identify M/B, the PD gains, the transition model and the observation model from a data "
                    "set folder (manifest.csv + one CSV per trial; see docs/identify.md) and write a "
                    "controller parameter TOML.")
    p.add_argument("dir", metavar="DIR", help="data set folder with manifest.csv")
    p.add_argument("--out", required=True, metavar="F.toml", help="parameter file to write")
    p.add_argument("--figures", metavar="DIR", help="write the figures (PNG) into this folder")
    p.add_argument("--features", choices=("error_vector", "log_norms"), default="error_vector",
                   help="observation features: the paper's z = [e; ed] (default) or the prototype's log-norms")
    p.add_argument("--mass", type=float, default=2.0, metavar="KG", help="M [kg], measured (Eq. 51; default 2.0)")
    p.add_argument("--cutoff", type=float, default=6.0, metavar="HZ", help="low-pass cutoff [Hz] (default 6)")
    p.add_argument("--order", type=int, default=4, help="Butterworth order of one pass (default 4)")
    p.add_argument("--edge-trim", type=float, default=0.5, metavar="S",
                   help="[s] dropped at both ends of each trial before the fits (default 0.5)")
    p.add_argument("--transition-dt", type=float, default=0.01, metavar="S",
                   help="[s] step the transitions are fitted at (default 0.01, the filter's 100 Hz)")
    p.add_argument("--samples-per-cycle", type=int, default=1000, metavar="N", help="A.1 resampling N (default 1000)")
    p.add_argument("--reference", metavar="CSV",
                   help="use this path CSV (p_x, p_y, p_z [, t]) as gamma instead of fitting it (A.1)")
    p.add_argument("--quiet", action="store_true", help="no progress messages on stderr")
    p.set_defaults(func=run)


def _load_reference(path: str):
    if not os.path.isfile(path):
        raise rgc.Error(f"--reference: {path}: file not found")
    if hasattr(rgc, "ReferenceTrajectory") and hasattr(rgc.ReferenceTrajectory, "from_csv"):
        return rgc.ReferenceTrajectory.from_csv(path)
    from .reference import SplineReference
    from .synthetic import load_path_csv

    try:
        return SplineReference(*load_path_csv(path))
    except (ValueError, IndexError) as exc:
        raise rgc.Error(f"--reference: {path}: not a path CSV with columns p_x, p_y, p_z ({exc})") from None


def run(args: argparse.Namespace) -> int:
    from .pipeline import IdentificationOptions, identify, progress_to_stderr, write_params
    from .signals import FilterOptions

    out_dir = os.path.dirname(os.path.abspath(args.out))
    if not os.path.isdir(out_dir):
        raise rgc.Error(f"--out: folder {out_dir} does not exist")
    if not os.path.isdir(args.dir):
        raise rgc.Error(f"{args.dir}: not a folder")
    options = IdentificationOptions(
        mass_kg=args.mass,
        filter=FilterOptions(cutoff_hz=args.cutoff, order=args.order, edge_trim_s=args.edge_trim),
        features=args.features, transition_dt_s=args.transition_dt, samples_per_cycle=args.samples_per_cycle,
        reference=_load_reference(args.reference) if args.reference else None,
        progress=None if args.quiet else progress_to_stderr)
    result = identify(args.dir, options)
    write_params(result, args.out)
    if args.figures:
        from .figures import write_figures

        if not args.quiet:
            progress_to_stderr(f"writing figures to {args.figures}")
        write_figures(result, args.figures)
    print(summary(result))
    print(f"wrote {args.out}")
    return 0


def summary(result) -> str:
    """A short table of the estimates and their goodness of fit."""
    tr = result.transitions
    pseudo = 1.0 - tr.log_likelihood.sum() / tr.null_log_likelihood.sum() if tr.null_log_likelihood.sum() < 0 else float("nan")
    rows = [
        ("reference (A.1)", f"S = {result.reference.duration:.3f} s", f"R^2 = {result.reference_r2:.4f}, RMS {1000 * result.reference_rms_m:.2f} mm"),
        ("M (given, Eq. 51)", f"{result.M:.3f} kg", ""),
        ("B (Eq. 53)", f"{result.B:.3f} N s/m", f"R^2 = {result.damping.r2:.3f}"),
        ("K_p, B_p (Eq. 56)", f"{result.K_p:.3f} N/m, {result.B_p:.3f} N s/m", f"R^2 = {result.physical.r2:.3f}"),
        ("K_v, B_v (Eq. 58)", f"{result.K_v:.3f} N/m, {result.B_v:.3f} N s/m", f"R^2 = {result.verbal.r2:.3f}"),
        ("a, b, c (Eqs. 60-62)", f"{int(tr.counts.sum())} steps", f"log L = {tr.log_likelihood.sum():.1f} (pseudo R^2 = {pseudo:.3f})"),
        (f"observations (Eq. 64, {result.observations.features})", f"{int(result.observations.counts.sum())} samples",
         f"log L = {result.observations.log_likelihood.sum():.1f}"),
    ]
    w0 = max(len(r[0]) for r in rows)
    w1 = max(len(r[1]) for r in rows)
    return "\n".join(f"{a.ljust(w0)}  {b.ljust(w1)}  {c}".rstrip() for a, b, c in rows)


if __name__ == "__main__":  # pragma: no cover
    from rgc.cli import main

    sys.exit(main(["identify", *sys.argv[1:]]))

"""``rgc-study hw-check``, and the real-robot options of ``rgc-study trial`` (docs/hardware.md).

``register(subparsers)`` adds ``hw-check``. ``add_trial_arguments(parser)`` adds ``--robot``,
``--robot-ip``, ``--hw-config`` and ``--dry-run`` to the study's ``trial`` parser, and
``trial_function(args)`` returns the hardware trial runner when ``--robot-ip`` is given (None keeps
the simulator); rgc.study.cli calls both through ``rgc.robots``.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import rgc
from rgc.cli import UsageError

from .ur import RATES_HZ, URConfig


def _positive(name: str):
    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a number, got {text!r}") from None
        if not v > 0:
            raise argparse.ArgumentTypeError(f"{name} must be > 0, got {text!r}")
        return v
    return parse


def load_hw_config(path: str | None, **overrides) -> URConfig:
    """URConfig from a TOML file (top-level keys = URConfig fields, ``[command_check]`` table) and
    command-line overrides (None values are ignored). \\throws rgc.ConfigError naming the key."""
    data: dict = {}
    if path is not None:
        import tomllib

        p = Path(path)
        if not p.is_file():
            raise rgc.ConfigError(f"--hw-config {path}: no such file")
        try:
            data = tomllib.loads(p.read_text(encoding="utf-8"))
        except tomllib.TOMLDecodeError as exc:
            raise rgc.ConfigError(f"--hw-config {path}: {exc}") from None
    data.update({k: v for k, v in overrides.items() if v is not None})
    try:
        return URConfig.from_dict(data)
    except rgc.ConfigError as exc:
        raise rgc.ConfigError(f"{path}: {exc}" if path else str(exc)) from None
    except TypeError as exc:
        raise rgc.ConfigError(f"hardware config{f' {path}' if path else ''}: {exc}") from None


def cmd_hw_check(args) -> int:
    from .hwcheck import format_report, hw_check

    cfg = load_hw_config(args.hw_config, robot=args.robot, host=args.robot_ip, connect_timeout_s=args.timeout)
    report = hw_check(cfg, duration_s=args.duration)
    print(json.dumps(report, indent=2) if args.json else format_report(report))
    return 0 if report["ok"] else 1


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "hw-check", help="connect to a UR arm, read its state, rate, F/T noise and safety status (moves nothing)",
        description="Connect to a UR arm through ur_rtde (pip install 'rgc[ur]'), read it for a while and "
                    "report the controller version, sample rate, F/T noise and safety status. Uploads no "
                    "control script and moves nothing. Exit 0 if the arm is ready, 1 if it is stopped.")
    p.add_argument("--robot-ip", required=True, metavar="IP", help="the robot's IP address")
    p.add_argument("--robot", choices=sorted(RATES_HZ), default=None,
                   help="ur5e (e-Series, 500 Hz; default) or ur5 (CB3, 125 Hz)")
    p.add_argument("--duration", type=_positive("--duration"), default=2.0, help="seconds of reading (default 2)")
    p.add_argument("--timeout", type=_positive("--timeout"), default=None,
                   help="connection timeout in seconds (default 3)")
    p.add_argument("--hw-config", metavar="TOML", help="hardware config file (docs/hardware.md)")
    p.add_argument("--json", action="store_true", help="print the figures as JSON")
    p.set_defaults(func=cmd_hw_check)


def add_trial_arguments(p: argparse.ArgumentParser) -> None:
    """The real-robot options of ``rgc-study trial``."""
    g = p.add_argument_group("real robot (pip install 'rgc[ur]'; docs/hardware.md)")
    g.add_argument("--robot", choices=sorted(RATES_HZ), default=None,
                   help="run on a real ur5e (500 Hz) or ur5 (CB3, 125 Hz) instead of the simulator")
    g.add_argument("--robot-ip", metavar="IP", default=None, help="the robot's IP address")
    g.add_argument("--hw-config", metavar="TOML", default=None, help="hardware config file")
    g.add_argument("--dry-run", action="store_true",
                   help="run the whole loop on the robot's state but send zero velocity")


def trial_function(args):
    """The hardware trial runner for these arguments, or None for the simulator."""
    robot = getattr(args, "robot", None)
    ip = getattr(args, "robot_ip", None)
    if robot is None and ip is None:
        if getattr(args, "dry_run", False):
            raise UsageError("--dry-run needs --robot-ip (it is a real-robot option)")
        return None
    if ip is None:
        raise UsageError("--robot needs --robot-ip IP")
    from .trial import hardware_trial_function

    cfg = load_hw_config(getattr(args, "hw_config", None), robot=robot, host=ip)
    return hardware_trial_function(cfg, dry_run=bool(getattr(args, "dry_run", False)))


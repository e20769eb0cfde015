"""Test double of ur_rtde's Python interfaces (no robot involved).

``FakeRTDEControlInterface``, ``FakeRTDEReceiveInterface`` and ``FakeDashboardClient`` have the
method names and signatures of ``rtde_control.RTDEControlInterface``,
``rtde_receive.RTDEReceiveInterface`` and ``dashboard_client.DashboardClient`` (ur_rtde 1.6) for the
subset rgc uses. They share one ``URRTDEDouble``: a point-mass "robot" that integrates the last
``speedL`` twist once per ``waitPeriod``, an F/T sensor (``force(t)`` plus a bias that
``zeroFtSensor`` removes), the RTDE watchdog, and injectable faults (protective stop, emergency
stop, a lost connection). Every call is recorded in ``URRTDEDouble.calls`` as
``(interface, method, args)`` and, with ``log_path``, appended as one JSON line per call (flushed
at once, so a process killed by a signal still leaves its log).

This is a test double, not a simulator of a UR arm: there are no joint dynamics, no acceleration
limits and no controller delay; joint positions are constant. It exists to check what rgc sends
to ur_rtde, in what order, and how rgc reacts to what ur_rtde reports. It is used by
tests/python/test_hardware.py and by ``python -m rgc.bench hardware``.
"""
from __future__ import annotations

import datetime
import json
import math
import time
from typing import Callable, Sequence

# UR safety modes (ur_rtde getSafetyMode).
SAFETY_NORMAL = 1
SAFETY_PROTECTIVE_STOP = 3
SAFETY_ROBOT_EMERGENCY_STOP = 7

ROBOT_MODE_RUNNING = 7


class URRTDEDouble:
    """State shared by the fake control, receive and dashboard interfaces of one fake robot.

    Args:
      rate_hz: the robot's RTDE rate [Hz] (500 e-Series, 125 CB3).
      polyscope_version: what the dashboard reports (``"URSoftware 5.11..."`` = e-Series).
      pose0: initial TCP pose [x y z rx ry rz] ([m], axis-angle [rad]) in base.
      force: ``force(t) -> 6 floats``, the wrench [N; N m] a person applies at sample time t [s].
      ft_bias: F/T sensor offset [N; N m] until ``zeroFtSensor`` is called.
      protective_stop_at / emergency_stop_at: period index (count of ``waitPeriod`` calls) at which
        the robot enters that safety mode (motion stops, the control script stops).
      disconnect_at: period index from which the receive getters raise RuntimeError (lost link).
      stale_from: period index from which the receive interface stops getting new samples (its
        time stamp and values freeze, as when the RTDE stream stalls).
      unreachable: the constructors raise RuntimeError as ur_rtde does without a robot.
      tcp_offset: what ``getTCPOffset`` reports.
      realtime: ``waitPeriod`` sleeps to the period's deadline like ur_rtde (else returns at once).
      log_path: file to append one JSON line per call to.
    """

    def __init__(
        self,
        rate_hz: float = 500.0,
        *,
        polyscope_version: str = "URSoftware 5.11.1.108318 (Mar 22 2021)",
        pose0: Sequence[float] = (0.40, -0.10, 0.30, 0.0, math.pi, 0.0),
        force: Callable[[float], Sequence[float]] | None = None,
        ft_bias: Sequence[float] = (0.0,) * 6,
        protective_stop_at: int | None = None,
        emergency_stop_at: int | None = None,
        disconnect_at: int | None = None,
        stale_from: int | None = None,
        unreachable: bool = False,
        tcp_offset: Sequence[float] = (0.0,) * 6,
        realtime: bool = False,
        log_path: str | None = None,
    ) -> None:
        self.rate_hz = float(rate_hz)
        self.period = 1.0 / self.rate_hz
        self.polyscope_version = polyscope_version
        self.pose = [float(v) for v in pose0]
        self.twist = [0.0] * 6  # [m/s; rad/s] what the arm is doing now
        self.force = force or (lambda t: (0.0,) * 6)
        self.ft_bias = [float(v) for v in ft_bias]
        self.ft_zero = [0.0] * 6
        self.protective_stop_at = protective_stop_at
        self.emergency_stop_at = emergency_stop_at
        self.disconnect_at = disconnect_at
        self.stale_from = stale_from
        self.unreachable = unreachable
        self.tcp_offset = [float(v) for v in tcp_offset]
        self.realtime = realtime
        self.t = 0.0  # [s] robot clock (getTimestamp)
        self.periods = 0  # waitPeriod calls so far
        self.safety_mode = SAFETY_NORMAL
        self.script_running = False
        self.watchdog_hz: float | None = None
        self.last_kick_t = 0.0
        self.watchdog_tripped = False
        self.payload: tuple[float, list[float]] | None = None
        self.calls: list[tuple[str, str, tuple]] = []
        self._log = open(log_path, "a", buffering=1) if log_path else None

    # -- factories with the constructor signatures of ur_rtde ------------------------------------
    def control_factory(self, hostname: str, frequency: float = -1.0, rt_priority: int = 0) -> "FakeRTDEControlInterface":
        return FakeRTDEControlInterface(self, hostname, frequency, rt_priority=rt_priority)

    def receive_factory(self, hostname: str, frequency: float = -1.0, rt_priority: int = 0) -> "FakeRTDEReceiveInterface":
        return FakeRTDEReceiveInterface(self, hostname, frequency, rt_priority=rt_priority)

    def dashboard_factory(self, hostname: str, port: int = 29999, verbose: bool = False) -> "FakeDashboardClient":
        return FakeDashboardClient(self, hostname)

    # -- call log ---------------------------------------------------------------------------------
    def record(self, interface: str, method: str, args: tuple = ()) -> None:
        self.calls.append((interface, method, args))
        if self._log is not None:
            self._log.write(json.dumps([interface, method, [_plain(a) for a in args], self.t]) + "\n")

    def names(self, interface: str | None = None) -> list[str]:
        """Method names called so far, in order (optionally of one interface)."""
        return [m for i, m, _ in self.calls if interface is None or i == interface]

    # -- the fake robot ---------------------------------------------------------------------------
    def raw_wrench(self) -> list[float]:
        person = list(self.force(self.t))
        return [person[i] + self.ft_bias[i] for i in range(6)]

    def advance(self) -> None:
        """One robot period: integrate the twist, then apply faults and the watchdog."""
        dt = self.period
        self.periods += 1
        if self.stale_from is not None and self.periods > self.stale_from:
            return  # the stream stalled: nothing the receive interface reports changes any more
        for i in range(6):
            self.pose[i] += self.twist[i] * dt
        self.t += dt
        if self.protective_stop_at is not None and self.periods >= self.protective_stop_at:
            self._halt(SAFETY_PROTECTIVE_STOP)
        if self.emergency_stop_at is not None and self.periods >= self.emergency_stop_at:
            self._halt(SAFETY_ROBOT_EMERGENCY_STOP)
        if self.watchdog_hz is not None and self.script_running:
            if self.t - self.last_kick_t > 1.0 / self.watchdog_hz + 1e-9:
                self.watchdog_tripped = True
                self.script_running = False
                self.twist = [0.0] * 6

    def _halt(self, mode: int) -> None:
        if self.safety_mode == SAFETY_NORMAL:
            self.safety_mode = mode
        self.twist = [0.0] * 6
        self.script_running = False

    def connected_or_raise(self) -> None:
        if self.disconnect_at is not None and self.periods >= self.disconnect_at:
            raise RuntimeError("RTDEReceiveInterface: connection to the robot lost (test double)")

    def close_log(self) -> None:
        if self._log is not None:
            self._log.close()
            self._log = None


def _plain(a):
    if isinstance(a, datetime.timedelta):
        return a.total_seconds()
    if isinstance(a, (list, tuple)):
        return [float(v) for v in a]
    return a


class _Pacer:
    """initPeriod/waitPeriod as ur_rtde has them: waitPeriod(t_start) returns at t_start + period."""

    def __init__(self, robot: URRTDEDouble, name: str) -> None:
        self._robot = robot
        self._name = name
        self._t0 = time.perf_counter()

    def initPeriod(self) -> datetime.timedelta:
        self._robot.record(self._name, "initPeriod")
        return datetime.timedelta(seconds=time.perf_counter() - self._t0)

    def waitPeriod(self, t_cycle_start: datetime.timedelta) -> None:
        self._robot.record(self._name, "waitPeriod", (t_cycle_start,))
        if self._robot.realtime:
            deadline = self._t0 + t_cycle_start.total_seconds() + self._robot.period
            while True:  # ur_rtde sleeps most of the period, then spins
                left = deadline - time.perf_counter()
                if left <= 0:
                    break
                if left > 0.0005:
                    time.sleep(left - 0.0003)
        self._robot.advance()


class FakeRTDEControlInterface(_Pacer):
    """Test double of ``rtde_control.RTDEControlInterface`` (the methods rgc calls)."""

    def __init__(self, robot: URRTDEDouble, hostname: str, frequency: float = -1.0, *, rt_priority: int = 0) -> None:
        robot.record("control", "__init__", (hostname, frequency, rt_priority))
        if robot.unreachable:
            raise RuntimeError(f"Error: Could not connect to: {hostname} at 30004, verify the IP")
        super().__init__(robot, "control")
        self._connected = True
        robot.script_running = True  # ur_rtde uploads and starts its control script here

    def _motion_ok(self) -> bool:
        r = self._robot
        return self._connected and r.script_running and r.safety_mode == SAFETY_NORMAL

    def isConnected(self) -> bool:
        self._robot.record("control", "isConnected")
        return self._connected

    def isProgramRunning(self) -> bool:
        self._robot.record("control", "isProgramRunning")
        return self._robot.script_running

    def getTCPOffset(self) -> list[float]:
        self._robot.record("control", "getTCPOffset")
        return list(self._robot.tcp_offset)

    def setPayload(self, mass: float, cog: list[float]) -> bool:
        self._robot.record("control", "setPayload", (mass, cog))
        self._robot.payload = (float(mass), [float(c) for c in cog])
        return True

    def setWatchdog(self, min_frequency: float = 10.0) -> bool:
        self._robot.record("control", "setWatchdog", (min_frequency,))
        self._robot.watchdog_hz = float(min_frequency)
        self._robot.last_kick_t = self._robot.t
        return True

    def kickWatchdog(self) -> bool:
        self._robot.record("control", "kickWatchdog")
        self._robot.last_kick_t = self._robot.t
        return True

    def zeroFtSensor(self) -> bool:
        self._robot.record("control", "zeroFtSensor")
        if not self._motion_ok():
            return False
        self._robot.ft_zero = self._robot.raw_wrench()
        return True

    def speedL(self, xd: list[float], acceleration: float = 0.25, time: float = 0.0) -> bool:
        self._robot.record("control", "speedL", (list(xd), acceleration, time))
        if not self._motion_ok():
            return False
        self._robot.twist = [float(v) for v in xd]
        return True

    def speedStop(self, a: float = 10.0) -> bool:
        self._robot.record("control", "speedStop", (a,))
        self._robot.twist = [0.0] * 6
        return self._connected

    def stopScript(self) -> None:
        self._robot.record("control", "stopScript")
        self._robot.script_running = False
        self._robot.twist = [0.0] * 6

    def disconnect(self) -> None:
        self._robot.record("control", "disconnect")
        self._connected = False


class FakeRTDEReceiveInterface(_Pacer):
    """Test double of ``rtde_receive.RTDEReceiveInterface`` (the methods rgc calls)."""

    def __init__(self, robot: URRTDEDouble, hostname: str, frequency: float = -1.0, *, rt_priority: int = 0) -> None:
        robot.record("receive", "__init__", (hostname, frequency, rt_priority))
        if robot.unreachable:
            raise RuntimeError(f"Error: Could not connect to: {hostname} at 30004, verify the IP")
        super().__init__(robot, "receive")
        self._connected = True

    def _get(self, name: str):
        self._robot.record("receive", name)
        self._robot.connected_or_raise()

    def getTimestamp(self) -> float:
        self._get("getTimestamp")
        return self._robot.t

    def getActualTCPPose(self) -> list[float]:
        self._get("getActualTCPPose")
        return list(self._robot.pose)

    def getActualTCPSpeed(self) -> list[float]:
        self._get("getActualTCPSpeed")
        return list(self._robot.twist)

    def getActualTCPForce(self) -> list[float]:
        self._get("getActualTCPForce")
        raw = self._robot.raw_wrench()
        return [raw[i] - self._robot.ft_zero[i] for i in range(6)]

    def getActualQ(self) -> list[float]:
        self._get("getActualQ")
        return [0.0, -1.5708, 1.5708, -1.5708, -1.5708, 0.0]

    def getActualQd(self) -> list[float]:
        self._get("getActualQd")
        return [0.0] * 6

    def getSafetyMode(self) -> int:
        self._get("getSafetyMode")
        return self._robot.safety_mode

    def isProtectiveStopped(self) -> bool:
        self._get("isProtectiveStopped")
        return self._robot.safety_mode == SAFETY_PROTECTIVE_STOP

    def isEmergencyStopped(self) -> bool:
        self._get("isEmergencyStopped")
        return self._robot.safety_mode == SAFETY_ROBOT_EMERGENCY_STOP

    def getRobotMode(self) -> int:
        self._get("getRobotMode")
        return ROBOT_MODE_RUNNING

    def getPayload(self) -> float:
        self._get("getPayload")
        return self._robot.payload[0] if self._robot.payload else 0.0

    def isConnected(self) -> bool:
        self._robot.record("receive", "isConnected")
        return self._connected

    def disconnect(self) -> None:
        self._robot.record("receive", "disconnect")
        self._connected = False


class FakeDashboardClient:
    """Test double of ``dashboard_client.DashboardClient`` (connect, polyscopeVersion, disconnect)."""

    def __init__(self, robot: URRTDEDouble, hostname: str, port: int = 29999, verbose: bool = False) -> None:
        self._robot = robot
        robot.record("dashboard", "__init__", (hostname,))

    def connect(self, timeout_ms: int = 2000) -> None:
        self._robot.record("dashboard", "connect", (timeout_ms,))
        if self._robot.unreachable:
            raise RuntimeError("connect: Connection refused")

    def polyscopeVersion(self) -> str:
        self._robot.record("dashboard", "polyscopeVersion")
        return self._robot.polyscope_version

    def disconnect(self) -> None:
        self._robot.record("dashboard", "disconnect")

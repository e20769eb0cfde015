"""A UR5e moving its tool along the authors' recorded reference path, by velocity IK.

Run: .venv/bin/python examples/ur5e_kinematics.py
Prints the tool pose at a working configuration, the Jacobian's conditioning, and tracks 30 cm of
straight-line motion at 0.1 m/s with `ik_velocity`, integrating the joints at 500 Hz and reporting
how far the tool ended from where it should be, then solves the final pose back with `ik_position`.
"""
from __future__ import annotations

import numpy as np

import rgc

robot = rgc.RobotModel.ur5e()
q = np.array([0.0, -1.57, 1.57, -1.57, -1.57, 0.0])  # elbow up, tool pointing down
T0 = robot.fk(q)
print(robot)
print("tool0 position at q0 [m]:", np.round(T0[:3, 3], 4))
sv = np.linalg.svd(robot.jacobian(q), compute_uv=False)
print(f"Jacobian singular values: max {sv.max():.3f}, min {sv.min():.3f}")

dt, speed = 0.002, 0.1  # [s], [m/s]
direction = np.array([1.0, 0.5, 0.0]) / np.linalg.norm([1.0, 0.5, 0.0])
steps = int(0.3 / speed / dt)
for _ in range(steps):
    twist = np.concatenate([speed * direction, np.zeros(3)])
    q = q + robot.ik_velocity(q, twist) * dt
T1 = robot.fk(q)
target = T0[:3, 3] + 0.3 * direction
print(f"moved {np.linalg.norm(T1[:3, 3] - T0[:3, 3]):.4f} m; "
      f"end error {1000 * np.linalg.norm(T1[:3, 3] - target):.3f} mm; "
      f"orientation drift {np.degrees(np.arccos(np.clip((np.trace(T0[:3, :3].T @ T1[:3, :3]) - 1) / 2, -1, 1))):.4f} deg")
q_ik, ok = robot.ik_position(T1, q + 0.05)
print(f"ik_position converged: {ok}; round trip error {np.abs(robot.fk(q_ik) - T1).max():.2e}")

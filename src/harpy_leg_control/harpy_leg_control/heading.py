"""Turning on the spot: the heading reference a yaw-rate command drives, and the thrusters' yaw PD
(no ROS; beyond the paper).

Harpy has no hip yaw joint and its point feet give no yaw moment, so the only yaw actuator is the
thrusters' differential fore-aft force (:mod:`harpy_leg_control.thrust_allocation`: the mounts sit
+/- a to the sides of the torso, a = 0.20 m in config/harpy.yaml, so a fore-aft difference
f_R,x - f_L,x gives the yaw moment a (f_R,x - f_L,x) about base z). The yaw PD of the leg controller

    M_z = -k_p remainder(psi - psi_ref, 2 pi) - k_d (omega_z - omega_cmd)

holds the heading psi (the yaw of the estimated base orientation, odom; the IMU's own orientation)
at psi_ref with k_p, and damps the yaw rate omega_z (about base z, gyro minus bias; the world z rate
for small tilt) towards the commanded rate omega_cmd with k_d. The reference advances at the
command, psi_ref(t_k) = psi_ref(t_{k-1}) + omega_cmd (t_k - t_{k-1}), so at a steady turn the
heading error and the rate error are both zero. While the command is non-zero the reference is kept
within an error limit of the heading: a robot held back (thrusters saturated, a foot caught) does
not wind the reference up and then spin to catch up. With a zero command the reference stands still
and nothing is limited, so the paper's behaviour (a fixed heading, yaw_ref_rad) is exactly that of
a controller without turning.
"""

from __future__ import annotations

import math


class HeadingReference:
    """psi_ref of the yaw PD (odom, rad) for a yaw-rate command (rad/s, odom z), on sim-time stamps."""

    def __init__(self) -> None:
        self.offset_rad = 0.0
        """What the command has added to the fixed reference so far, rad."""
        self._last_stamp_ns: int | None = None

    def update(self, stamp_ns: int, fixed_reference_rad: float, heading_rad: float,
               yaw_rate_rad_s: float, error_limit_rad: float) -> float:
        """The reference at ``stamp_ns``: ``fixed_reference_rad`` (the yaw_ref_rad parameter) plus the
        command integrated since the first stamp, held within ``error_limit_rad`` (> 0) of
        ``heading_rad`` while the command is non-zero. A stamp not newer than the last one adds
        nothing."""
        last, self._last_stamp_ns = self._last_stamp_ns, stamp_ns
        if yaw_rate_rad_s == 0.0 or last is None or stamp_ns <= last:
            return fixed_reference_rad + self.offset_rad
        self.offset_rad += yaw_rate_rad_s * (stamp_ns - last) * 1e-9
        lead = math.remainder(fixed_reference_rad + self.offset_rad - heading_rad, math.tau)
        if abs(lead) > error_limit_rad:
            self.offset_rad -= lead - math.copysign(error_limit_rad, lead)
        return fixed_reference_rad + self.offset_rad


def clamp_yaw_rate(yaw_rate_rad_s: float, max_yaw_rate_rad_s: float) -> float:
    """The yaw-rate command limited to +/- ``max_yaw_rate_rad_s`` (rad/s, >= 0)."""
    return min(max(yaw_rate_rad_s, -max_yaw_rate_rad_s), max_yaw_rate_rad_s)


def yaw_moment(heading_rad: float, reference_rad: float, yaw_rate_rad_s: float, commanded_rate_rad_s: float,
               kp: float, kd: float) -> float:
    """Thruster yaw moment about base z, N m, of the PD above (heading and reference odom, rad; rates
    rad/s; kp N m/rad, kd N m s/rad)."""
    error = math.remainder(heading_rad - reference_rad, math.tau)
    return -kp * error - kd * (yaw_rate_rad_s - commanded_rate_rad_s)

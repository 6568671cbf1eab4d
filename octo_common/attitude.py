"""ZYX Euler angles and the body-to-NED quaternion, both ways (SPEC §2 conventions).

Owns: the two conversions every part uses (the simulator's state messages and its
tumbling integration, the plant, the telemetry, the controller's decoding).
Must not: import anything but ``math``: the plant, the core and the links use it alike.
"""

from __future__ import annotations

import math

_TWO_PI = 2.0 * math.pi


def euler_to_quaternion(phi: float, theta: float, psi: float) -> tuple:
    """ZYX Euler angles (rad) to the body-to-NED quaternion ``(w, x, y, z)``."""
    cr, sr = math.cos(0.5 * phi), math.sin(0.5 * phi)
    cp, sp = math.cos(0.5 * theta), math.sin(0.5 * theta)
    cy, sy = math.cos(0.5 * psi), math.sin(0.5 * psi)
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)


def quaternion_to_euler(qw: float, qx: float, qy: float, qz: float,
                        near=None) -> tuple[float, float, float]:
    """ZYX Euler angles of a unit quaternion: ``phi`` and ``psi`` in (-pi, pi], or, with
    ``near`` (phi, theta, psi), shifted by whole turns to lie nearest it (angles that are
    not wrapped, as the plant's).  A non-finite quaternion gives non-finite angles."""
    phi = math.atan2(2.0 * (qw * qx + qy * qz), 1.0 - 2.0 * (qx * qx + qy * qy))
    sin_theta = 2.0 * (qw * qy - qz * qx)
    theta = math.asin(-1.0 if sin_theta < -1.0 else (1.0 if sin_theta > 1.0 else sin_theta))
    psi = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    if near is not None:
        phi += _TWO_PI * round((near[0] - phi) / _TWO_PI)
        psi += _TWO_PI * round((near[2] - psi) / _TWO_PI)
    return phi, theta, psi

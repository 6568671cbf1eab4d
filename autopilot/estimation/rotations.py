"""The small rotation and matrix helpers of the filter: a quaternion's rotation matrix,
a quaternion turned by a body-frame rotation vector, the inverse of a 3x3 covariance,
angle wrapping and the tilt-compensated magnetic heading.

Owns: these pure functions (math and numpy only).
Must not: hold state.
"""

from __future__ import annotations

import math

import numpy as np


def quat_to_rotation(w: float, x: float, y: float, z: float) -> list:
    return [[1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)],
            [2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)],
            [2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)]]


def quat_multiply_rotvec(q: list, rx: float, ry: float, rz: float) -> list:
    """``q (x) exp(r / 2)`` for a body-frame rotation vector ``r``, normalised."""
    angle = math.sqrt(rx * rx + ry * ry + rz * rz)
    if angle > 1e-12:
        s = math.sin(0.5 * angle) / angle
        dw, dx, dy, dz = math.cos(0.5 * angle), rx * s, ry * s, rz * s
    else:
        dw, dx, dy, dz = 1.0, 0.5 * rx, 0.5 * ry, 0.5 * rz
    w, x, y, z = q
    nw = w * dw - x * dx - y * dy - z * dz
    nx = w * dx + x * dw + y * dz - z * dy
    ny = w * dy - x * dz + y * dw + z * dx
    nz = w * dz + x * dy - y * dx + z * dw
    n = 1.0 / math.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
    return [nw * n, nx * n, ny * n, nz * n]


def inverse3(m: np.ndarray) -> np.ndarray:
    """The inverse of a 3x3 symmetric positive definite matrix (cofactors)."""
    (a, b, c), (_, e, f), (_, _, i) = m.tolist()
    A, B, C = e * i - f * f, c * f - b * i, b * f - c * e
    det = a * A + b * B + c * C
    r = 1.0 / det
    return np.array(((A * r, B * r, C * r),
                     (B * r, (a * i - c * c) * r, (b * c - a * f) * r),
                     (C * r, (b * c - a * f) * r, (a * e - b * b) * r)))


def wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def tilt_compensated_heading(mx: float, my: float, mz: float, phi: float,
                             theta: float) -> float:
    """Magnetic heading (rad) of a body-frame field reading at roll ``phi``, pitch
    ``theta``."""
    sf, cf = math.sin(phi), math.cos(phi)
    st, ct = math.sin(theta), math.cos(theta)
    x_level = ct * mx + st * sf * my + st * cf * mz
    y_level = cf * my - sf * mz
    return math.atan2(-y_level, x_level)

"""The plant's attitude integration for a tumbling vehicle (tilt beyond 70 degrees).

Owns one thing: integrating the body of :class:`sim_bridge.plant.OctorotorPlant` over
one call of ``advance`` when its pitch is so large that the ZYX Euler-angle rates
(``psi_dot = (q sin phi + r cos phi) / cos theta``, SPEC §4) are near their
singularity at 90 degrees.  The attitude is carried as a unit quaternion
``q_dot = 1/2 q (x) [0, w]`` for the call and handed back as ZYX Euler angles, kept
continuous with the angles it started from.  The equations of the body rates,
the forces, the gusts and the ground contact are the plant's (SPEC §4), with the
same classical RK4 substeps and the same rotor forces per stage.

It must not be used for an upright vehicle: the paper's flights never reach it
(tilt limit 30 degrees, loss at 60), so their Euler-angle integration, and their
results, are untouched.  Pure computation on floats; no state of its own.

Owns: the quaternion integration of a tumbling body for the plant.
Must not: hold state between calls, or integrate an upright vehicle.
"""

from __future__ import annotations

import math

from octo_common.attitude import euler_to_quaternion, quaternion_to_euler

#: Below this ``cos(theta)`` (theta beyond 70 degrees) the plant integrates a quaternion.
TUMBLING_COS_THETA = math.cos(math.radians(70.0))


def _derivative(qw, qx, qy, qz, vx, vy, vz, p, q, r, forces, gust, consts):
    g, c_p, c_q, c_r, k_r = consts
    ft, fp, fq, fr, gp, gq = forces
    wp, wq, wr = gust
    # R e3, the body z axis in NED
    ex = 2.0 * (qx * qz + qw * qy)
    ey = 2.0 * (qy * qz - qw * qx)
    ez = 1.0 - 2.0 * (qx * qx + qy * qy)
    return (
        vx, vy, vz,
        0.5 * (-qx * p - qy * q - qz * r),
        0.5 * (qw * p + qy * r - qz * q),
        0.5 * (qw * q + qz * p - qx * r),
        0.5 * (qw * r + qx * q - qy * p),
        -ft * ex, -ft * ey, g - ft * ez,
        q * (c_p * r - gp) + fp + wp,
        p * (c_q * r + gq) + fq + wq,
        c_r * p * q + fr + wr - k_r * r,
    )


def advance_tumbling(state: tuple, stage: list, plan: tuple, t0: float, consts: tuple,
                     gust, ground: bool, on_ground: bool) -> tuple:
    """One call of the plant's ``advance`` on a quaternion.

    ``state`` is the plant state at ``t0``, ``stage`` the rotor forces at the RK4 stage
    times, ``plan`` the plant's step plan, ``consts`` ``(g, c_p, c_q, c_r, k_r)``,
    ``gust`` the gust sampler or None.  Returns ``(state, on_ground, impact)`` with
    ``impact`` ``(speed, t)`` at a touchdown from the air, else None.
    """
    n, h, hh, h6, _, offsets, _ = plan
    x, y, z, phi, th, psi, vx, vy, vz, p, q, r = state
    s = [x, y, z, *euler_to_quaternion(phi, th, psi), vx, vy, vz, p, q, r]
    impact = None
    wind = (0.0, 0.0, 0.0)
    for j in range(n):
        f1, f2, f4 = stage[2 * j], stage[2 * j + 1], stage[2 * j + 2]
        if gust is not None:
            wind = gust(t0 + offsets[j])
        k1 = _derivative(*s[3:], f1, wind, consts)
        s2 = [a + hh * b for a, b in zip(s, k1)]
        k2 = _derivative(*s2[3:], f2, wind, consts)
        s3 = [a + hh * b for a, b in zip(s, k2)]
        k3 = _derivative(*s3[3:], f2, wind, consts)
        s4 = [a + h * b for a, b in zip(s, k3)]
        k4 = _derivative(*s4[3:], f4, wind, consts)
        s = [a + h6 * (b1 + 2.0 * (b2 + b3) + b4) for a, b1, b2, b3, b4 in zip(s, k1, k2, k3, k4)]
        norm = math.sqrt(s[3] * s[3] + s[4] * s[4] + s[5] * s[5] + s[6] * s[6])
        s[3:7] = [c / norm for c in s[3:7]]
        if ground:
            if s[2] >= 0.0 and s[9] >= 0.0:
                if not on_ground:
                    impact = (math.sqrt(s[7] ** 2 + s[8] ** 2 + s[9] ** 2), t0 + offsets[j] + h)
                # rest level, heading kept (as the plant's Euler-angle path does)
                heading = quaternion_to_euler(*s[3:7], near=(0.0, 0.0, psi))[2]
                s = [s[0], s[1], 0.0, *euler_to_quaternion(0.0, 0.0, heading),
                     0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
                on_ground = True
            else:
                on_ground = False
    phi, th, psi = quaternion_to_euler(*s[3:7], near=(phi, th, psi))
    return ((s[0], s[1], s[2], phi, th, psi, s[7], s[8], s[9], s[10], s[11], s[12]),
            on_ground, impact)

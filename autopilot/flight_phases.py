"""The phases a navigation plan is made of, and the straight segments they fly.

A plan (:class:`autopilot.navigator.Navigator`) is a list of phases: idle on the
ground, hold, move along a :class:`Segment`, brake, take off, land or descend (both
end with the touchdown test of :class:`Touchdown`), follow the vehicle (ALTCTL), follow
offboard setpoints, or call back into the navigator.  Each phase's ``step`` returns
the position demand for one instant, or None (motors stopped).  The module
docstring of :mod:`autopilot.navigator` says what each mode flies with them.

Owns: the phases' own state (their segment, their timers) and the landing constants.
Must not: read a clock or a socket, change the navigator's plan or mode (a phase asks
the navigator through its methods), or run the control law.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from octo_common.scenario import Reference

if TYPE_CHECKING:
    from autopilot.navigator import Navigator, NavParams

M = mavlink
ON_GROUND = M.MAV_LANDED_STATE_ON_GROUND
IN_AIR = M.MAV_LANDED_STATE_IN_AIR
TAKING_OFF = M.MAV_LANDED_STATE_TAKEOFF
LANDING = M.MAV_LANDED_STATE_LANDING

LAND_FAST_ABOVE_M = 5.0        # AUTO.LAND descends at MPC_Z_VEL_MAX_DN above this height
TOUCHDOWN_STILL_S = 1.0        # still this long to declare touchdown ...
TOUCHDOWN_SPEED = 0.15         # ... below this speed (m/s)
TOUCHDOWN_RESISTED_M = 0.3     # ... with the demand this far below the vehicle
LAND_FLOOR_M = 1.0             # the landing demand stops this far below home altitude
IN_AIR_ABOVE_M = 0.5           # a takeoff is in the air above this height


class Segment:
    """A straight move of the demand from ``start`` to ``end`` beginning at ``t0``: a
    trapezoidal speed profile (initial speed ``v0`` along the line, top speed ``v_max``,
    acceleration ``accel``), ending at rest."""

    def __init__(self, start, end, t0: float, v_max: float, accel: float, v0: float = 0.0):
        self.start = tuple(float(v) for v in start)
        self.end = tuple(float(v) for v in end)
        self.t0 = t0
        d = [e - s for s, e in zip(self.start, self.end)]
        self.length = math.sqrt(sum(c * c for c in d))
        self.u = tuple(c / self.length for c in d) if self.length > 1e-9 else (0.0, 0.0, 0.0)
        a = accel
        v0 = max(0.0, v0)
        vp = max(v_max, v0)
        a_dec = a
        if self.length <= 1e-9:
            vp = v0 = 0.0
        elif (vp * vp - v0 * v0) / (2 * a) + vp * vp / (2 * a) > self.length:
            vp = math.sqrt((2 * a * self.length + v0 * v0) / 2)
            if vp < v0:                       # cannot stop in time at accel: brake harder
                vp = v0
                a_dec = v0 * v0 / (2 * self.length)
        self._v0, self._vp, self._a, self._a_dec = v0, vp, a, a_dec
        self._t1 = (vp - v0) / a
        self._d1 = (vp * vp - v0 * v0) / (2 * a)
        self._t3 = vp / a_dec if vp > 0 else 0.0
        d3 = vp * vp / (2 * a_dec) if vp > 0 else 0.0
        d2 = max(0.0, self.length - self._d1 - d3)
        self._t2 = d2 / vp if vp > 0 else 0.0
        self._d2 = d2
        self.duration = self._t1 + self._t2 + self._t3

    def progress(self, t: float) -> tuple[float, float, float]:
        """Distance along the line, speed and acceleration at time ``t``."""
        tau = t - self.t0
        if tau <= 0.0:
            return 0.0, self._v0, 0.0
        if tau < self._t1:
            return (self._v0 * tau + 0.5 * self._a * tau * tau, self._v0 + self._a * tau,
                    self._a)
        tau -= self._t1
        if tau < self._t2:
            return self._d1 + self._vp * tau, self._vp, 0.0
        tau -= self._t2
        if tau < self._t3:
            s = self._d1 + self._d2 + self._vp * tau - 0.5 * self._a_dec * tau * tau
            return min(s, self.length), max(0.0, self._vp - self._a_dec * tau), -self._a_dec
        return self.length, 0.0, 0.0

    def at(self, t: float) -> tuple[tuple, tuple, tuple, bool]:
        """Position, velocity, acceleration and whether the segment is over, at ``t``."""
        s, v, a = self.progress(t)
        pos = tuple(p + s * u for p, u in zip(self.start, self.u))
        return (pos, tuple(v * u for u in self.u), tuple(a * u for u in self.u),
                t - self.t0 >= self.duration)


def leg_speed(direction, params: NavParams, horizontal: float | None = None,
              vertical_up: float | None = None) -> float:
    """The speed along ``direction`` (unit NED vector) that keeps the horizontal part within
    the cruise speed (or ``horizontal``) and the vertical part within the climb or descent
    limit (or ``vertical_up`` for a climb)."""
    h = math.hypot(direction[0], direction[1])
    vz = direction[2]
    limits = []
    if h > 1e-9:
        limits.append((horizontal or params.cruise_speed) / h)
    if abs(vz) > 1e-9:
        up = vertical_up or params.climb_speed
        limits.append((up if vz < 0 else params.descent_speed) / abs(vz))
    return min(limits) if limits else params.cruise_speed


# ------------------------------------------------------------------- phases
class Phase:
    """One step of a plan.  ``start`` is called once, when it becomes the active phase."""

    flying = True          # False: motors stopped on the ground
    done = False

    def start(self, nav: Navigator, t: float, x) -> None:
        pass

    def step(self, nav: Navigator, t: float, x) -> Reference | None:
        raise NotImplementedError


class Idle(Phase):
    flying = False

    def step(self, nav, t, x):
        return None


class Hold(Phase):
    """Hold the demand where it is (``duration`` None: for ever)."""

    def __init__(self, duration: float | None = None, seq: int | None = None):
        self.duration = duration
        self.seq = seq

    def start(self, nav, t, x):
        self.t0 = t
        self.point = nav.sp_position()

    def step(self, nav, t, x):
        if self.duration is not None and t - self.t0 >= self.duration:
            self.done = True
        return nav.demand(self.point, (0.0, 0.0, 0.0))


class Move(Phase):
    """Move the demand along a segment to ``target`` (NED; None components: keep), then
    wait until the vehicle is within the acceptance radii when ``accept`` is set."""

    def __init__(self, target, accept: tuple | None = None, speed: float | None = None,
                 vertical_up: float | None = None, seq: int | None = None,
                 psi: float | None = None):
        self.target = target
        self.accept = accept
        self.speed = speed
        self.vertical_up = vertical_up
        self.seq = seq
        self.psi = psi

    def start(self, nav, t, x):
        p = nav.sp_position()
        end = tuple(p[i] if self.target[i] is None else self.target[i] for i in range(3))
        seg = Segment(p, end, t, 1.0, 1.0)
        v = leg_speed(seg.u, nav.params, self.speed or nav.cruise_speed, self.vertical_up)
        self.segment = Segment(p, end, t, v, nav.params.accel)
        if self.psi is not None:
            nav.psi = self.psi

    def step(self, nav, t, x):
        pos, vel, acc, over = self.segment.at(t)
        if over:
            if self.accept is None:
                self.done = True
            else:
                horizontal, vertical = self.accept
                end = self.segment.end
                self.done = (math.hypot(x[0] - end[0], x[1] - end[1]) <= horizontal
                             and abs(x[2] - end[2]) <= vertical)
        return nav.demand(pos, vel, acc)


class Brake(Phase):
    """Bring a moving demand to rest along its own direction at the acceleration limit."""

    def start(self, nav, t, x):
        p, v = nav.sp_position(), nav.sp_velocity()
        speed = math.sqrt(sum(c * c for c in v))
        if speed < 1e-6:
            self.segment = None
            return
        stop = speed * speed / (2 * nav.params.accel)
        end = tuple(pi + vi / speed * stop for pi, vi in zip(p, v))
        self.segment = Segment(p, end, t, speed, nav.params.accel, v0=speed)

    def step(self, nav, t, x):
        if self.segment is None:
            self.done = True
            return nav.demand(nav.sp_position(), (0.0, 0.0, 0.0))
        pos, vel, acc, over = self.segment.at(t)
        self.done = over
        return nav.demand(pos, vel, acc)


class Takeoff(Phase):
    """Climb vertically to ``z`` (NED) at the takeoff speed."""

    def __init__(self, z: float, seq: int | None = None):
        self.z = z
        self.seq = seq

    def start(self, nav, t, x):
        p = nav.sp_position()
        if nav.landed_state == ON_GROUND:
            p = (x[0], x[1], x[2])           # from where the vehicle rests
            nav.set_sp(p, (0.0, 0.0, 0.0))
            nav.set_landed(TAKING_OFF)
        self.move = Move((p[0], p[1], self.z), accept=(math.inf, nav.params.altitude_radius),
                          vertical_up=nav.params.takeoff_speed)
        self.move.start(nav, t, x)

    def step(self, nav, t, x):
        ref = self.move.step(nav, t, x)
        if nav.landed_state == TAKING_OFF and nav.height(x) > IN_AIR_ABOVE_M:
            nav.set_landed(IN_AIR)
        if self.move.done:
            if nav.landed_state == TAKING_OFF:
                nav.set_landed(IN_AIR)
            self.done = True
        return ref


class Touchdown(Phase):
    """A descent that ends on the ground: the touchdown test Land and Descend share."""

    def start(self, nav, t, x):
        self.t_prev = t
        self.still_since = None
        self.touched = False
        nav.set_landed(LANDING)

    def _elapsed(self, t) -> float:
        dt = max(0.0, t - self.t_prev)
        self.t_prev = t
        return dt

    def _touched_down(self, nav, t, x, demand_z: float, speed: float) -> bool:
        """Whether the vehicle has touched down: slower than ``TOUCHDOWN_SPEED``, resting
        (the ground holds it ``TOUCHDOWN_RESISTED_M`` above the demand ``demand_z``, or it
        is at home height) for ``TOUCHDOWN_STILL_S``; then the navigator is told."""
        resting = (demand_z - x[2] >= TOUCHDOWN_RESISTED_M or nav.height(x) <= 0.0)
        if not (speed < TOUCHDOWN_SPEED and resting):
            self.still_since = None
            return False
        if self.still_since is None:
            self.still_since = t
            return False
        if t - self.still_since < TOUCHDOWN_STILL_S:
            return False
        self.touched = self.done = True
        nav.touchdown(t, x)
        return True


class Land(Touchdown):
    """Descend until touchdown, then stop the motors."""

    def __init__(self, seq: int | None = None):
        self.seq = seq

    def step(self, nav, t, x):
        if self.touched:
            return None
        dt = self._elapsed(t)
        p = list(nav.sp_position())
        height = nav.height_of(p[2])
        rate = nav.params.descent_speed if height > LAND_FAST_ABOVE_M else nav.params.land_speed
        floor = nav.home[2] + LAND_FLOOR_M
        p[2] = min(p[2] + rate * dt, floor)
        vz = rate if p[2] < floor else 0.0
        speed = math.sqrt(x[6] ** 2 + x[7] ** 2 + x[8] ** 2)
        if self._touched_down(nav, t, x, p[2], speed):
            return None
        return nav.demand(tuple(p), (0.0, 0.0, vz))


class Descend(Touchdown):
    """Descend without a horizontal position (the module's docstring)."""

    def start(self, nav, t, x):
        super().start(nav, t, x)
        self.z = x[2]                     # from where the vehicle is

    def step(self, nav, t, x):
        if self.touched:
            return None
        dt = self._elapsed(t)
        rate = nav.params.land_speed
        floor = nav.home[2] + LAND_FLOOR_M
        self.z = min(self.z + rate * dt, floor)
        vz = rate if self.z < floor else 0.0
        if self._touched_down(nav, t, x, self.z, abs(x[8])):
            return None
        return nav.demand((x[0], x[1], self.z), (0.0, 0.0, vz))


class Follow(Phase):
    """ALTCTL: hold the altitude, damp the horizontal velocity (the horizontal demand is
    where the vehicle is)."""

    def start(self, nav, t, x):
        self.z = nav.sp_position()[2]

    def step(self, nav, t, x):
        return nav.demand((x[0], x[1], self.z), (0.0, 0.0, 0.0))


class Offboard(Phase):
    def start(self, nav, t, x):
        self.t_prev = t

    def step(self, nav, t, x):
        sp = nav.offboard
        dt = max(0.0, t - self.t_prev)
        self.t_prev = t
        if sp is None or t - sp.t > nav.params.offboard_loss_s:
            self.done = True
            nav.offboard_lost(t, x)
            return nav.demand(nav.sp_position(), (0.0, 0.0, 0.0))
        if sp.yaw is not None:
            nav.psi = sp.yaw
        elif sp.yaw_rate is not None:
            nav.psi += sp.yaw_rate * dt
        vel = sp.velocity or (0.0, 0.0, 0.0)
        if sp.position is not None:
            pos = sp.position
        else:
            p = nav.sp_position()
            pos = tuple(pi + vi * dt for pi, vi in zip(p, vel)) if sp.velocity else p
        if nav.landed_state == ON_GROUND and pos[2] < x[2] - 0.1:
            nav.set_landed(TAKING_OFF)
        if nav.landed_state == TAKING_OFF and nav.height(x) > IN_AIR_ABOVE_M:
            nav.set_landed(IN_AIR)
        return nav.demand(pos, vel)


class Call(Phase):
    """Run ``fn(nav, t, x)`` once (a mission's DO item, the end of a plan)."""

    def __init__(self, fn, seq: int | None = None):
        self.fn = fn
        self.seq = seq

    def step(self, nav, t, x):
        self.done = True
        self.fn(nav, t, x)
        return None if nav.landed_state == ON_GROUND else nav.demand(nav.sp_position(),
                                                                     nav.sp_velocity())


# --------------------------------------------------------------- navigator

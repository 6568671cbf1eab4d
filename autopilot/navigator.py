"""Navigation: what the flight modes fly, as a moving position demand for the core.

The paper's controller (the x-y PD and the sliding-mode inner loop of
:mod:`autopilot.control`) does the flying in every mode; this module only decides
where the position demand is at each instant.  It is pure: the flight controller
passes the time, the vehicle state and the requests it receives, and applies the
:class:`octo_common.scenario.Reference` (or ``None``: motors stopped on the ground)
and the :class:`NavEvent` list each step returns.  No sockets, clocks or globals.

Guidance.  Every motion is a straight :class:`Segment` from where the demand is to
where it should go, with a trapezoidal speed profile: it accelerates at
``MPC_ACC_HOR`` to the leg's speed (``MPC_XY_CRUISE`` horizontally,
``MPC_Z_VEL_MAX_UP`` / ``MPC_Z_VEL_MAX_DN`` vertically, whichever binds), cruises and
brakes to rest at the end.  The demand carries the segment's velocity and
acceleration, which the position loop uses as its velocity reference (the D term acts
on ``v - v_ref``) and as a tilt feedforward, so the vehicle flies on the demand
instead of trailing it.  The paper's attitude loop is slow (its slowest poles are at
about 1.8 rad/s), so the default acceleration is a gentle 1 m/s^2: at 2 m/s^2 a 10 m
leg overshoots by 1.1 m, at 1 m/s^2 by 0.4 m.  A demand in motion is
first braked to rest along its own direction before a new segment starts, so the
demand never jumps.  The vehicle comes to rest at each waypoint.

Modes (PX4's, :mod:`octo_common.modes`):

- POSCTL and AUTO.LOITER hold the point where the demand comes to rest; on the
  ground they keep the motors stopped.  With no sticks, POSCTL is a position hold.
- ALTCTL holds the altitude and damps the horizontal velocity to zero, letting the
  vehicle drift (the horizontal demand follows the vehicle).
- AUTO.TAKEOFF climbs vertically at ``MPC_TKO_SPEED`` to ``MIS_TAKEOFF_ALT`` above
  home (or the commanded altitude), then switches to AUTO.LOITER.
- AUTO.LAND descends at ``MPC_Z_VEL_MAX_DN`` down to 5 m above home, then at
  ``MPC_LAND_SPEED``.  Touchdown is declared when the vehicle has been still for
  1 s with the demand at least 0.3 m below it (it rests on something) or at or
  below home altitude; the motors stop then and the vehicle disarms
  ``COM_DISARM_LAND`` seconds later.
- Descend (PX4's failsafe without a horizontal position; reported as AUTO.LAND) lets
  the horizontal demand follow the vehicle, so that only its estimated velocity is
  damped (no point is held), and lowers the altitude demand at ``MPC_LAND_SPEED``;
  touchdown as AUTO.LAND's, on the vertical speed alone (the horizontal one is dead
  reckoning then).
- AUTO.RTL climbs to ``RTL_RETURN_ALT`` above home if lower, flies home at cruise
  speed and lands.
- AUTO.MISSION flies the uploaded items in order (see :meth:`Navigator._item_plan`);
  after the last one it holds (AUTO.LOITER) or, after a landing, disarms.  Started
  on the ground, a mission that does not begin with a takeoff item takes off to
  ``MIS_TAKEOFF_ALT`` first.
- OFFBOARD follows the latest :class:`OffboardSetpoint` (position, velocity or both;
  a velocity alone moves the demand at that velocity).  Entering it needs a setpoint
  younger than ``COM_OF_LOSS_T``; when they stop for that long the failsafe
  ``COM_OBL_RC_ACT`` takes over.

Armed on the ground (all rotors stopped at arming), the vehicle idles with the
motors stopped until a mode or command makes it take off; it disarms by itself
after ``COM_DISARM_PRFLT`` seconds of that (PX4's behaviour).

Owns: the position demand, the mode's plan, the landed state.
Must not: read a clock or a socket, run the control law, or arm and disarm by itself
(it asks, by an event).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.flight_phases import (
    IN_AIR,
    IN_AIR_ABOVE_M,
    ON_GROUND,
    Brake,
    Call,
    Descend,
    Follow,
    Hold,
    Idle,
    Land,
    Move,
    Offboard,
    Phase,
    Takeoff,
)
from autopilot.mission import MissionItem
from octo_common import hil, modes
from octo_common.scenario import Reference

M = mavlink


@dataclass(frozen=True)
class NavParams:
    """The navigation settings, from the parameters of the same meaning (their values and
    defaults live in ``params/mavlink_parameters.yaml``; :func:`nav_params_from`)."""

    cruise_speed: float               # MPC_XY_CRUISE, m/s
    climb_speed: float                # MPC_Z_VEL_MAX_UP, m/s
    descent_speed: float              # MPC_Z_VEL_MAX_DN, m/s
    land_speed: float                 # MPC_LAND_SPEED, m/s
    takeoff_speed: float              # MPC_TKO_SPEED, m/s
    accel: float                      # MPC_ACC_HOR, m/s^2 (along every segment)
    takeoff_alt: float                # MIS_TAKEOFF_ALT, m above home
    rtl_alt: float                    # RTL_RETURN_ALT, m above home
    acceptance_radius: float          # NAV_ACC_RAD, m (horizontal)
    altitude_radius: float            # NAV_MC_ALT_RAD, m
    disarm_land_s: float              # COM_DISARM_LAND, s
    disarm_preflight_s: float         # COM_DISARM_PRFLT, s
    offboard_loss_s: float            # COM_OF_LOSS_T, s
    offboard_loss_action: int         # COM_OBL_RC_ACT: 0 position, 3 return, 4 land, 5 hold


@dataclass(frozen=True)
class NavEvent:
    """Something the flight controller reports or acts on.

    kinds: ``mode`` (value: the new FlightMode, text: why), ``reached`` (value: the
    mission seq), ``current`` (value: the mission seq now flown), ``mission_complete``,
    ``landed``, ``in_air``, ``disarm`` (text: why), ``say`` (text, value: severity)."""

    kind: str
    value: object = None
    text: str = ""


@dataclass(frozen=True)
class OffboardSetpoint:
    """One SET_POSITION_TARGET_LOCAL_NED, in the local NED frame (None: not given)."""

    t: float
    position: tuple | None = None
    velocity: tuple | None = None
    yaw: float | None = None
    yaw_rate: float | None = None


class Navigator:
    def __init__(self, params: NavParams, origin: hil.Home):
        self.params = params
        self.origin = origin
        self.mode = modes.POSCTL
        self.landed_state = ON_GROUND
        self.home: tuple | None = None          # home (NED), set at the first arming
        self.psi = 0.0
        self._sp = (0.0, 0.0, 0.0)
        self._sp_vel = (0.0, 0.0, 0.0)
        self.plan: deque[Phase] = deque()
        self.phase: Phase | None = None
        self.mission: tuple[MissionItem, ...] = ()
        self.mission_seq = 0
        self.mission_state = M.MISSION_STATE_NOT_STARTED
        self.offboard: OffboardSetpoint | None = None
        self.cruise_override: float | None = None
        self.armed = False
        self._events: list[NavEvent] = []
        self._idle_since: float | None = None
        self._disarm_at: float | None = None

    # ---------------------------------------------------------- helpers
    @property
    def cruise_speed(self) -> float:
        return self.cruise_override or self.params.cruise_speed

    def sp_position(self) -> tuple:
        return self._sp

    def sp_velocity(self) -> tuple:
        return self._sp_vel

    def set_sp(self, pos, vel) -> None:
        self._sp = tuple(float(v) for v in pos)
        self._sp_vel = tuple(float(v) for v in vel)

    def demand(self, pos, vel, acc=(0.0, 0.0, 0.0)) -> Reference:
        self.set_sp(pos, vel)
        return Reference(self._sp[0], self._sp[1], self._sp[2], self.psi,
                         self._sp_vel[0], self._sp_vel[1], acc[0], acc[1])

    def height_of(self, z: float) -> float:
        return (self.home[2] if self.home else 0.0) - z

    def height(self, x) -> float:
        """Height of the vehicle above home (m)."""
        return self.height_of(x[2])

    def emit(self, kind: str, value=None, text: str = "") -> None:
        self._events.append(NavEvent(kind, value, text))

    def take_events(self) -> list[NavEvent]:
        """The events of the requests since the last step (a request made while disarmed
        is not followed by a step)."""
        events, self._events = self._events, []
        return events

    def say(self, text: str, severity: int = M.MAV_SEVERITY_INFO) -> None:
        self.emit("say", severity, text)

    def set_landed(self, state: int) -> None:
        if state != self.landed_state:
            self.landed_state = state
            if state == IN_AIR:
                self.emit("in_air")

    def _set_plan(self, phases, t: float, x) -> None:
        self.plan = deque(phases)
        self.phase = None
        self._advance(t, x)

    def _advance(self, t: float, x) -> None:
        while self.plan:
            self.phase = self.plan.popleft()
            self.phase.start(self, t, x)
            return
        self.phase = None

    def _switch(self, mode: modes.FlightMode, why: str = "") -> None:
        if mode != self.mode:
            self.mode = mode
            self.emit("mode", mode, why)

    def update_params(self, params: NavParams) -> None:
        self.params = params

    def to_ned(self, item: MissionItem) -> tuple:
        """An item's position in the local NED frame (None where it means "where it is":
        latitude and longitude both 0)."""
        if item.x == 0 and item.y == 0:
            north = east = None
        else:
            north, east, _ = hil.global_to_ned(self.origin, item.lat_deg, item.lon_deg,
                                               self.origin.alt_m)
        if item.frame in (M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
            down = self.home[2] - item.z
        else:
            down = -(item.z - self.origin.alt_m)
        return north, east, down

    # ----------------------------------------------------- plans per mode
    def _brake_then(self, *phases) -> list:
        return [Brake(), *phases]

    def _hold_plan(self) -> list:
        if self.landed_state == ON_GROUND:
            return [Idle()]
        return self._brake_then(Hold())

    def _land_plan(self, seq: int | None = None) -> list:
        if self.landed_state == ON_GROUND:
            return [Idle()]
        return self._brake_then(Land(seq))

    def _rtl_plan(self, x, seq: int | None = None) -> list:
        if self.landed_state == ON_GROUND:
            return [Idle()]
        home = self.home
        z_return = min(x[2], self.sp_position()[2], home[2] - self.params.rtl_alt)
        return self._brake_then(Move((None, None, z_return)),
                                Move((home[0], home[1], None)), Land(seq))

    def _takeoff_plan(self, z: float) -> list:
        if self.landed_state == ON_GROUND:
            return [Takeoff(z), Call(lambda nav, t, x: nav._takeoff_done())]
        return self._brake_then(Move((None, None, z)),
                                Call(lambda nav, t, x: nav._takeoff_done()))

    def _takeoff_done(self) -> None:
        if self.mode == modes.TAKEOFF:
            self._switch(modes.LOITER, "takeoff complete")
            self.plan = deque([Hold()])

    def _mode_plan(self, mode: modes.FlightMode, x) -> list:
        if mode in (modes.POSCTL, modes.LOITER):
            return self._hold_plan()
        if mode == modes.ALTCTL:
            return [Idle()] if self.landed_state == ON_GROUND else self._brake_then(Follow())
        if mode == modes.TAKEOFF:
            return self._takeoff_plan(self.home[2] - self.params.takeoff_alt)
        if mode == modes.LAND:
            return self._land_plan()
        if mode == modes.RTL:
            return self._rtl_plan(x)
        if mode == modes.OFFBOARD:
            return [Offboard()]
        if mode == modes.MISSION:
            return self._mission_plan(self.mission_seq)
        raise ValueError(f"no plan for {mode.name}")

    # ------------------------------------------------------------ mission
    def _item_plan(self, item: MissionItem) -> list:
        """The phases of one mission item:

        - NAV_WAYPOINT: move to it, wait until within the acceptance radius (param2, else
          NAV_ACC_RAD) and NAV_MC_ALT_RAD, report it reached, hold param1 seconds;
        - NAV_LOITER_TIME: the same, holding param1 seconds;
        - NAV_TAKEOFF: climb to its altitude (from the ground: vertically);
        - NAV_LAND: move to its position at the present altitude and land;
        - NAV_RETURN_TO_LAUNCH: as AUTO.RTL;
        - DO_CHANGE_SPEED: param2 (m/s) becomes the cruise speed (-1: back to MPC_XY_CRUISE).
        Heading: param4 of a waypoint in degrees when given (NaN: keep)."""
        seq, cmd, p = item.seq, item.command, self.params
        if cmd == M.MAV_CMD_DO_CHANGE_SPEED:
            def change(nav, t, x, speed=item.param2):
                nav.cruise_override = speed if speed > 0 else None
                nav.emit("reached", seq)
            return [Call(change, seq)]
        if cmd == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return self._rtl_plan_from_mission(seq)
        north, east, down = self.to_ned(item)
        reached = Call(lambda nav, t, x: nav.emit("reached", seq), seq)
        if cmd == M.MAV_CMD_NAV_TAKEOFF:
            if self.landed_state == ON_GROUND:
                return [Takeoff(down, seq), reached]
            return [Move((None, None, down), accept=(math.inf, p.altitude_radius), seq=seq),
                    reached]
        if cmd == M.MAV_CMD_NAV_LAND:
            return [Move((north, east, None), seq=seq), Land(seq), reached]
        radius = item.param2 if (cmd == M.MAV_CMD_NAV_WAYPOINT and item.param2 > 0) \
            else p.acceptance_radius
        psi = math.radians(item.param4) if (cmd == M.MAV_CMD_NAV_WAYPOINT
                                             and math.isfinite(item.param4)) else None
        hold = item.param1 if math.isfinite(item.param1) and item.param1 > 0 else 0.0
        phases = [Move((north, east, down), accept=(radius, p.altitude_radius), seq=seq,
                        psi=psi), reached]
        if hold > 0:
            phases.append(Hold(hold, seq))
        return phases

    def _rtl_plan_from_mission(self, seq: int) -> list:
        def rtl(nav, t, x):
            nav.plan.extendleft(reversed(nav._rtl_plan(x, seq)[1:]))
        return [Call(rtl, seq), Call(lambda nav, t, x: nav.emit("reached", seq), seq)]

    def _mission_plan(self, seq: int) -> list:
        phases: list[Phase] = []
        if self.landed_state == ON_GROUND:
            first = self.mission[seq] if seq < len(self.mission) else None
            if first is None or first.command != M.MAV_CMD_NAV_TAKEOFF:
                phases.append(Takeoff(self.home[2] - self.params.takeoff_alt))
        else:
            phases.append(Brake())
        phases.append(Call(lambda nav, t, x: nav._next_item(seq)))
        return phases

    def _next_item(self, seq: int) -> None:
        if seq >= len(self.mission):
            self._mission_complete()
            return
        self.mission_seq = seq
        self.mission_state = M.MISSION_STATE_ACTIVE
        self.emit("current", seq)
        self.plan.extend(self._item_plan(self.mission[seq]))
        self.plan.append(Call(lambda nav, t, x: nav._next_item(seq + 1)))

    def _mission_complete(self) -> None:
        self.mission_state = M.MISSION_STATE_COMPLETE
        self.emit("mission_complete")
        self.cruise_override = None
        if self.landed_state == ON_GROUND:
            self.plan = deque([Idle()])
        else:
            self._switch(modes.LOITER, "mission complete")
            self.plan = deque([Hold()])

    def set_mission(self, items: tuple, t: float, x) -> None:
        """A new mission (an upload or a clear).  Flying AUTO.MISSION, the vehicle holds."""
        self.mission = tuple(items)
        self.mission_seq = 0
        self.mission_state = (M.MISSION_STATE_NOT_STARTED if items
                              else M.MISSION_STATE_NO_MISSION)
        if self.mode == modes.MISSION and self.armed:
            self._switch(modes.LOITER, "mission changed")
            self._set_plan(self._hold_plan(), t, x)

    def set_mission_current(self, seq: int, t: float, x) -> bool:
        if not 0 <= seq < len(self.mission):
            return False
        self.mission_seq = seq
        if self.mode == modes.MISSION and self.armed and self.landed_state != ON_GROUND:
            self._set_plan(self._mission_plan(seq), t, x)
        return True

    # ------------------------------------------------------------ requests
    def arm(self, t: float, x, rotors_stopped: bool) -> None:
        """Arming: home is set here (PX4 sets it at arming); on the ground the motors
        stay stopped until a takeoff."""
        self.armed = True
        self.home = (x[0], x[1], x[2])
        self.psi = x[5]
        self.set_sp((x[0], x[1], x[2]), (0.0, 0.0, 0.0))
        self.landed_state = ON_GROUND if rotors_stopped else IN_AIR
        self._idle_since = None
        self._disarm_at = None
        self.cruise_override = None
        mode = self.mode
        if mode == modes.MISSION and not self.mission:
            mode = modes.LOITER
        if mode == modes.OFFBOARD and not self.offboard_fresh(t):
            mode = modes.LOITER
        self._switch(mode)
        self._set_plan(self._mode_plan(mode, x), t, x)

    def disarm(self) -> None:
        self.armed = False
        self.plan.clear()
        self.phase = None
        self.landed_state = ON_GROUND
        if self.mode in (modes.TAKEOFF, modes.LAND, modes.RTL):
            self._switch(modes.LOITER)

    def offboard_fresh(self, t: float) -> bool:
        sp = self.offboard
        return sp is not None and t - sp.t <= self.params.offboard_loss_s

    def mode_refusal(self, mode: modes.FlightMode, t: float) -> str | None:
        """Why ``mode`` cannot be entered now (None: it can)."""
        if mode == modes.MISSION and not self.mission:
            return "no mission uploaded"
        if mode == modes.OFFBOARD and not self.offboard_fresh(t):
            return "no offboard setpoint stream"
        if self.armed and self.home is None:
            return "no home position"
        return None

    def set_mode(self, mode: modes.FlightMode, t: float, x, why: str = "") -> str | None:
        """Enter ``mode``; None when done, else why not (nothing changes then)."""
        reason = self.mode_refusal(mode, t)
        if reason is not None:
            return reason
        if mode == self.mode and self.armed and mode not in (modes.MISSION,):
            return None
        self._switch(mode, why)
        if self.armed:
            if mode == modes.MISSION and self.mission_state == M.MISSION_STATE_COMPLETE:
                self.mission_seq = 0
            self._set_plan(self._mode_plan(mode, x), t, x)
        return None

    def takeoff(self, t: float, x, z: float | None = None) -> str | None:
        """NAV_TAKEOFF: climb to ``z`` (NED; None: MIS_TAKEOFF_ALT above home)."""
        if not self.armed:
            return "not armed"
        target = self.home[2] - self.params.takeoff_alt if z is None else z
        if target > self.home[2] - IN_AIR_ABOVE_M:
            return f"takeoff altitude must be at least {IN_AIR_ABOVE_M} m above home"
        self._switch(modes.TAKEOFF, "takeoff")
        self._set_plan(self._takeoff_plan(target), t, x)
        return None

    def land(self, t: float, x, target=None) -> str | None:
        """NAV_LAND: land here, or at ``target`` (NED north, east; None: here)."""
        if not self.armed or self.landed_state == ON_GROUND:
            return "not flying"
        self._switch(modes.LAND, "land")
        move = [Move((target[0], target[1], None))] if target and target[0] is not None else []
        self._set_plan(self._brake_then(*move, Land()), t, x)
        return None

    def reposition(self, t: float, x, target, speed: float | None = None) -> str | None:
        """DO_REPOSITION: go to ``target`` (NED; None components: keep) and hold there."""
        if not self.armed or self.landed_state == ON_GROUND:
            return "not flying"
        self._switch(modes.LOITER, "reposition")
        self._set_plan(self._brake_then(Move(target, speed=speed), Hold()), t, x)
        return None

    def start_mission(self, t: float, x, first: int = 0) -> str | None:
        if not self.mission:
            return "no mission uploaded"
        if not 0 <= first < len(self.mission):
            return f"no mission item {first}"
        self.mission_seq = first
        self.mission_state = M.MISSION_STATE_ACTIVE
        self._switch(modes.MISSION, "mission start")
        if self.armed:
            self._set_plan(self._mission_plan(first), t, x)
        return None

    def set_offboard(self, sp: OffboardSetpoint) -> None:
        self.offboard = sp

    def failsafe(self, action: str, t: float, x, why: str) -> None:
        """Take a failsafe action: ``hold``, ``return``, ``land`` or ``descend`` (no
        horizontal position)."""
        mode = {"hold": modes.LOITER, "return": modes.RTL, "land": modes.LAND,
                "position": modes.POSCTL, "descend": modes.LAND}[action]
        if self.armed and self.home is not None:
            self._switch(mode, why)
            if action == "descend":
                plan = [Idle()] if self.landed_state == ON_GROUND else [Descend()]
            else:
                plan = self._mode_plan(mode, x)
            self._set_plan(plan, t, x)

    def offboard_lost(self, t: float, x) -> None:
        action = {0: "position", 3: "return", 4: "land", 5: "hold"}.get(
            self.params.offboard_loss_action, "position")
        self.say(f"offboard setpoints lost: {action}", M.MAV_SEVERITY_CRITICAL)
        self.failsafe(action, t, x, "offboard setpoints lost")

    def touchdown(self, t: float, x) -> None:
        self.set_landed(ON_GROUND)
        self.emit("landed")
        self._disarm_at = t + self.params.disarm_land_s

    # ---------------------------------------------------------------- step
    def step(self, t: float, x) -> tuple[Reference | None, list[NavEvent]]:
        """The demand at ``t`` for the state ``x`` (None: motors stopped) and the events."""
        ref = None
        for _ in range(8):                     # zero-duration phases chain within a step
            if self.phase is None:
                self._advance(t, x)
                if self.phase is None:
                    self.plan.append(Hold() if self.landed_state != ON_GROUND else Idle())
                    continue
            ref = self.phase.step(self, t, x)
            if not self.phase.done:
                break
            self.phase = None
        if ref is None and self.landed_state != ON_GROUND:
            ref = self.demand(self.sp_position(), (0.0, 0.0, 0.0))
        self._ground_timers(t, ref is None)
        events, self._events = self._events, []
        return ref, events

    def _ground_timers(self, t: float, idle: bool) -> None:
        if not self.armed:
            return
        if self._disarm_at is not None:
            if t >= self._disarm_at:
                self._disarm_at = None
                self.emit("disarm", text="landed")
            return
        if idle and self.landed_state == ON_GROUND:
            if self._idle_since is None:
                self._idle_since = t
            elif t - self._idle_since >= self.params.disarm_preflight_s > 0:
                self._idle_since = None
                self.emit("disarm", text="no takeoff")
        else:
            self._idle_since = None


def nav_params_from(table) -> NavParams:
    """The :class:`NavParams` from a parameter table (``table.get(name)``)."""
    names = {"cruise_speed": "MPC_XY_CRUISE", "climb_speed": "MPC_Z_VEL_MAX_UP",
             "descent_speed": "MPC_Z_VEL_MAX_DN", "land_speed": "MPC_LAND_SPEED",
             "takeoff_speed": "MPC_TKO_SPEED", "accel": "MPC_ACC_HOR",
             "takeoff_alt": "MIS_TAKEOFF_ALT", "rtl_alt": "RTL_RETURN_ALT",
             "acceptance_radius": "NAV_ACC_RAD", "altitude_radius": "NAV_MC_ALT_RAD",
             "disarm_land_s": "COM_DISARM_LAND", "disarm_preflight_s": "COM_DISARM_PRFLT",
             "offboard_loss_s": "COM_OF_LOSS_T", "offboard_loss_action": "COM_OBL_RC_ACT"}
    return NavParams(**{field: table.get(name) for field, name in names.items()})

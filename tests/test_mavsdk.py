"""MAVSDK (the real client, `mavsdk` from the package index, the native 4.x binding that
runs the MAVSDK C++ core in this process) connects to a running octo-autopilot beside an
octo-sim and flies it as a PX4 vehicle: telemetry and health, parameters, takeoff, a
mission, landing.

One vehicle and one MAVSDK instance serve the whole module; the tests run in file order
and each flight step needs the one before it (a test whose predecessor failed is skipped
and says which). Every await has its own time limit.

The vehicle flies in lockstep at twice real time at most (``LOCKSTEP_SPEEDUP``): what is
tested is MAVSDK's side of the protocol and the flight it commands, and the vehicle's
clock is the simulator's; the speedup is bounded so that the position stream (5 Hz of
wall time, from which the closest approach to each waypoint is taken) stays dense
along the track, and MAVSDK's wall-clock timeouts keep their meaning.
"""

import asyncio
import contextlib
import enum
import math
import signal
import time

import pytest
from conftest import free_udp_ports, lockstep_args, start_autopilot, start_sim

from octo_common.sitl_config import load_sitl

try:
    import mavsdk
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.failure import FailureAsync, FailureType, FailureUnit
    from mavsdk.asyncio.plugins.mission import MissionAsync, MissionItem, MissionPlan
    from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync
    from mavsdk.asyncio.plugins.param import ParamAsync
    from mavsdk.asyncio.plugins.telemetry import FlightMode, LandedState, TelemetryAsync
    from mavsdk.autopilot import Autopilot
    from mavsdk.vehicle import Vehicle

    MAVSDK_MISSING = None
except Exception as e:  # not installed, the gRPC 3.x package, or its library does not load
    MAVSDK_MISSING = f"{type(e).__name__}: {e}"

pytestmark = [
    pytest.mark.skipif(
        MAVSDK_MISSING is not None,
        reason=f"MAVSDK's native binding (mavsdk>=4.1, in the test extra) is not usable "
               f"here: {MAVSDK_MISSING}"),
    # the tests share the module's flight: one pytest-xdist worker runs them all
    pytest.mark.xdist_group("test_mavsdk"),
]

# Extra command-line arguments of the two processes: the realistic profile has flat ground
# at z = 0, where the vehicle starts resting with its rotors stopped and lands again.
PROFILE = "realistic"
LOCKSTEP_SPEEDUP = 2
SIM_LOCKSTEP, AUTOPILOT_LOCKSTEP = lockstep_args(LOCKSTEP_SPEEDUP)
SIM_ARGS = ("--profile", PROFILE, *SIM_LOCKSTEP)
AUTOPILOT_ARGS = ("--profile", PROFILE, *AUTOPILOT_LOCKSTEP)

TAKEOFF_ALT_M = 3.0
ALT_TOLERANCE_M = 0.3
SQUARE_SIDE_M = 5.0
CRUISE_M_S = 2.0
WAYPOINT_REACHED_M = 1.5  # MAVSDK's default acceptance radius (1 m) and a margin


class Flight:
    """The processes, the MAVSDK instance, its plugins, and what the tests achieved."""

    def __init__(self):
        self.procs = []
        self.fc = None
        self.mavsdk = None
        self.system = None
        self.log = []
        self.done = set()  # steps that succeeded: "connected", "airborne", ...
        sitl = load_sitl()
        self.home = (sitl.home_lat_deg, sitl.home_lon_deg, sitl.home_alt_m)

    def run(self, coro, timeout):
        """Run one test's coroutine on a fresh event loop, bounded as a whole."""
        return asyncio.run(asyncio.wait_for(coro, timeout))

    def require(self, step, by):
        if step not in self.done:
            pytest.skip(f"needs {step!r}, which {by} did not reach")

    def context(self):
        """The last lines of both processes and of MAVSDK, for an assertion message."""
        sim = "\n".join(self.procs[0].lines[-10:]) if self.procs else ""
        fc = "\n".join(self.fc.lines[-25:]) if self.fc else ""
        return (f"\n--- octo-sim:\n{sim}\n--- octo-autopilot:\n{fc}\n--- MAVSDK:\n"
                + "\n".join(self.log[-25:]))


async def bounded(awaitable, timeout, what):
    try:
        return await asyncio.wait_for(awaitable, timeout)
    except asyncio.TimeoutError:
        raise AssertionError(f"{what}: no answer within {timeout} s") from None


async def wait_until(getter, predicate, timeout, what, flight, period=0.1):
    """Poll getter() until predicate(value) holds; the last value goes in the message."""
    end = time.monotonic() + timeout
    value = None
    while time.monotonic() < end:
        value = await bounded(getter(), 5.0, what)
        if predicate(value):
            return value
        await asyncio.sleep(period)
    raise AssertionError(f"{what}: not within {timeout} s, last {describe(value)}"
                         f"{flight.context()}")


def describe(value):
    if isinstance(value, enum.Enum):
        return value.name
    if hasattr(value, "__dict__"):
        return {k: describe(v) for k, v in vars(value).items()}
    return value


def finite(*xs):
    return all(x is not None and math.isfinite(x) for x in xs)


def offset(lat_deg, lon_deg, north_m, east_m):
    """A point north_m, east_m from lat/lon (flat earth, fine for metres)."""
    r = 6378137.0
    return (lat_deg + math.degrees(north_m / r),
            lon_deg + math.degrees(east_m / (r * math.cos(math.radians(lat_deg)))))


def horizontal_m(lat1, lon1, lat2, lon2):
    r = 6378137.0
    dn = math.radians(lat2 - lat1) * r
    de = math.radians(lon2 - lon1) * r * math.cos(math.radians(lat1))
    return math.hypot(dn, de)


def square(home):
    """Four waypoints of a square north-east of home, 3 m above it, stopping at each."""
    corners = [(SQUARE_SIDE_M, 0.0), (SQUARE_SIDE_M, SQUARE_SIDE_M), (0.0, SQUARE_SIDE_M),
               (0.0, 0.0)]
    items = []
    for north, east in corners:
        lat, lon = offset(home[0], home[1], north, east)
        items.append(MissionItem(latitude_deg=lat, longitude_deg=lon,
                                 relative_altitude_m=TAKEOFF_ALT_M, is_fly_through=False))
    return items


@pytest.fixture(scope="module")
def flight():
    f = Flight()
    sim_port, gcs_local, gcs_remote = free_udp_ports(3)
    try:
        start_sim(f.procs, sim_port, *SIM_ARGS)
        f.fc = start_autopilot(f.procs, sim_port, gcs_local, gcs_remote, *AUTOPILOT_ARGS)
        assert f.fc.wait_for("simulator link up", 10.0), f.fc.output()

        def keep(level, message, file, line):
            f.log.append(f"{level.name} {message} ({file}:{line})")
            return False  # and print it as usual

        mavsdk.log_subscribe(keep)
        try:
            f.mavsdk = Mavsdk(Configuration.create_with_component_type(
                ComponentType.GROUND_STATION))
        except Exception as e:
            pytest.skip(f"MAVSDK cannot start here: {type(e).__name__}: {e}")

        async def connect():
            await f.mavsdk.add_any_connection(f"udpin://127.0.0.1:{gcs_remote}")
            return await f.mavsdk.first_autopilot(timeout_s=15.0)

        f.system = f.run(connect(), 20.0)
        if f.system is not None:
            f.done.add("connected")
            f.telemetry = TelemetryAsync(f.system)
            f.param = ParamAsync(f.system)
            f.action = ActionAsync(f.system)
            f.mission = MissionAsync(f.system)
            f.mission_raw = MissionRawAsync(f.system)
            f.failure = FailureAsync(f.system)
        yield f
    finally:
        for name in ("telemetry", "param", "action", "mission", "mission_raw", "failure"):
            if hasattr(f, name):
                getattr(f, name).destroy()
        if f.mavsdk is not None:
            f.mavsdk.destroy()
        with contextlib.suppress(Exception):
            mavsdk.log_unsubscribe()
        for p in reversed(f.procs):
            p.stop(signal.SIGKILL)


def test_mavsdk_discovers_a_px4_multicopter(flight):
    assert "connected" in flight.done, f"no autopilot discovered in 15 s{flight.context()}"

    async def check():
        s = flight.system
        assert await s.is_connected()
        assert await s.autopilot_type() == Autopilot.PX4
        assert await s.vehicle_type() == Vehicle.MULTICOPTER
        assert 1 in await bounded(s.component_ids(), 5.0, "component_ids")

    flight.run(check(), 20.0)


def test_telemetry_health_position_attitude_mode_and_armed_state(flight):
    flight.require("connected", "test_mavsdk_discovers_a_px4_multicopter")
    tel = flight.telemetry

    async def check():
        try:
            await wait_until(tel.health_all_ok, bool, 20.0, "health_all_ok", flight)
        except AssertionError as e:
            health = await bounded(tel.health(), 5.0, "health")
            raise AssertionError(f"{describe(health)}\n{e}") from None
        health = await bounded(tel.health(), 5.0, "health")
        assert health.is_armable, describe(health)

        home = await wait_until(
            tel.home, lambda h: finite(h.latitude_deg, h.longitude_deg, h.absolute_altitude_m),
            10.0, "home position", flight)
        lat, lon, alt = flight.home  # params/sitl.yaml
        assert horizontal_m(lat, lon, home.latitude_deg, home.longitude_deg) < 1.0, \
            describe(home)
        assert abs(home.absolute_altitude_m - alt) < 1.0, describe(home)
        pos = await wait_until(
            tel.position, lambda p: finite(p.latitude_deg, p.longitude_deg,
                                           p.relative_altitude_m), 10.0, "position", flight)
        assert horizontal_m(lat, lon, pos.latitude_deg, pos.longitude_deg) < 1.0, describe(pos)
        assert abs(pos.relative_altitude_m) < 0.5, describe(pos)

        att = await wait_until(
            tel.attitude_euler, lambda a: finite(a.roll_deg, a.pitch_deg, a.yaw_deg),
            10.0, "attitude", flight)
        assert abs(att.roll_deg) < 5.0 and abs(att.pitch_deg) < 5.0, describe(att)

        mode = await bounded(tel.flight_mode(), 5.0, "flight_mode")
        assert mode != FlightMode.UNKNOWN, mode
        assert await bounded(tel.armed(), 5.0, "armed") is False
        await wait_until(tel.landed_state, lambda s: s == LandedState.ON_GROUND, 10.0,
                         "landed state ON_GROUND", flight)
        assert await bounded(tel.in_air(), 5.0, "in_air") is False

    flight.run(check(), 60.0)
    flight.done.add("healthy")


def test_float_and_int_parameters_read_back_what_was_set(flight):
    flight.require("connected", "test_mavsdk_discovers_a_px4_multicopter")
    par = flight.param

    async def check():
        alt = await bounded(par.get_param_float("MIS_TAKEOFF_ALT"), 10.0, "get MIS_TAKEOFF_ALT")
        assert math.isfinite(alt)
        await bounded(par.set_param_float("MIS_TAKEOFF_ALT", TAKEOFF_ALT_M), 10.0,
                      "set MIS_TAKEOFF_ALT")
        assert await bounded(par.get_param_float("MIS_TAKEOFF_ALT"), 10.0,
                             "get MIS_TAKEOFF_ALT") == pytest.approx(TAKEOFF_ALT_M)

        cruise = await bounded(par.get_param_float("MPC_XY_CRUISE"), 10.0, "get MPC_XY_CRUISE")
        assert math.isfinite(cruise)
        await bounded(par.set_param_float("MPC_XY_CRUISE", CRUISE_M_S), 10.0,
                      "set MPC_XY_CRUISE")
        assert await bounded(par.get_param_float("MPC_XY_CRUISE"), 10.0,
                             "get MPC_XY_CRUISE") == pytest.approx(CRUISE_M_S)

        dll = await bounded(par.get_param_int("NAV_DLL_ACT"), 10.0, "get NAV_DLL_ACT")
        other = 2 if dll != 2 else 1
        await bounded(par.set_param_int("NAV_DLL_ACT", other), 10.0, "set NAV_DLL_ACT")
        assert await bounded(par.get_param_int("NAV_DLL_ACT"), 10.0, "get NAV_DLL_ACT") == other
        await bounded(par.set_param_int("NAV_DLL_ACT", dll), 10.0, "restore NAV_DLL_ACT")
        assert await bounded(par.get_param_int("NAV_DLL_ACT"), 10.0, "get NAV_DLL_ACT") == dll

        everything = await bounded(par.get_all_params(), 30.0, "get_all_params")
        floats = {p.name: p.value for p in everything.float_params}
        ints = {p.name: p.value for p in everything.int_params}
        assert floats["MIS_TAKEOFF_ALT"] == pytest.approx(TAKEOFF_ALT_M)
        assert floats["MPC_XY_CRUISE"] == pytest.approx(CRUISE_M_S)
        assert ints["NAV_DLL_ACT"] == dll

    flight.run(check(), 120.0)


def test_mission_uploads_downloads_and_clears(flight):
    flight.require("connected", "test_mavsdk_discovers_a_px4_multicopter")
    mission, raw = flight.mission, flight.mission_raw
    items = square(flight.home)

    async def check():
        await bounded(mission.upload_mission(MissionPlan(items)), 20.0, "upload_mission")

        plan = await bounded(mission.download_mission(), 20.0, "download_mission")
        got = plan.mission_items
        assert len(got) == len(items), [describe(x) for x in got]
        for sent, back in zip(items, got):
            assert back.latitude_deg == pytest.approx(sent.latitude_deg, abs=2e-7)
            assert back.longitude_deg == pytest.approx(sent.longitude_deg, abs=2e-7)
            assert back.relative_altitude_m == pytest.approx(TAKEOFF_ALT_M, abs=1e-3)
            assert back.is_fly_through is False

        # What the vehicle stored: NAV_WAYPOINTs (16) relative to home (MAVSDK sends
        # MAV_FRAME_GLOBAL_RELATIVE_ALT, 3; its _INT twin, 6, reads back the same).
        stored = await bounded(raw.download_mission(), 20.0, "mission_raw download")
        assert [(i.seq, i.frame in (3, 6), i.command, i.autocontinue) for i in stored] == [
            (k, True, 16, 1) for k in range(len(items))], [describe(i) for i in stored]

        await bounded(mission.clear_mission(), 20.0, "clear_mission")
        empty = await bounded(mission.download_mission(), 20.0, "download after clear")
        assert empty.mission_items == []

    flight.run(check(), 120.0)
    flight.done.add("missions")


def test_arm_take_off_to_3_m_and_hold(flight):
    flight.require("connected", "test_mavsdk_discovers_a_px4_multicopter")
    tel, action = flight.telemetry, flight.action

    async def check():
        await bounded(action.set_takeoff_altitude(TAKEOFF_ALT_M), 10.0, "set_takeoff_altitude")
        assert await bounded(action.get_takeoff_altitude(), 10.0,
                             "get_takeoff_altitude") == pytest.approx(TAKEOFF_ALT_M)
        await bounded(action.arm(), 10.0, "arm")
        await wait_until(tel.armed, bool, 5.0, "armed", flight)
        flight.done.add("armed")
        await bounded(action.takeoff(), 10.0, "takeoff")

        def at_altitude(p):
            return abs(p.relative_altitude_m - TAKEOFF_ALT_M) <= ALT_TOLERANCE_M

        await wait_until(tel.position, at_altitude, 30.0, f"altitude {TAKEOFF_ALT_M} m", flight)
        flight.done.add("airborne")
        end = time.monotonic() + 5.0
        held = []
        while time.monotonic() < end:
            pos = await bounded(tel.position(), 5.0, "position")
            assert at_altitude(pos), f"left {TAKEOFF_ALT_M} m while holding: {describe(pos)}"
            held.append(pos.relative_altitude_m)
            await asyncio.sleep(0.1)
        print(f"held {min(held):.3f}..{max(held):.3f} m for 5 s")
        assert await bounded(tel.in_air(), 5.0, "in_air") is True
        assert await bounded(tel.landed_state(), 5.0, "landed_state") == LandedState.IN_AIR
        assert await bounded(tel.flight_mode(), 5.0, "flight_mode") in (
            FlightMode.TAKEOFF, FlightMode.HOLD)

    flight.run(check(), 90.0)


def test_failure_plugin_kills_rotor_3_and_the_hover_holds(flight):
    """MAVSDK's failure plugin: MAV_CMD_INJECT_FAILURE motor 3 OFF, then OK."""
    flight.require("airborne", "test_arm_take_off_to_3_m_and_hold")
    tel, failure = flight.telemetry, flight.failure

    async def check():
        before = (await bounded(tel.position(), 5.0, "position")).relative_altitude_m
        await bounded(failure.inject(FailureUnit.SYSTEM_MOTOR, FailureType.OFF, 3), 10.0,
                      "inject motor 3 off")
        assert flight.fc.wait_for("rotor 3 failed", 2.0), flight.context()
        heights = []
        end = time.monotonic() + 4.0
        while time.monotonic() < end:
            heights.append((await bounded(tel.position(), 5.0, "position")).relative_altitude_m)
            await asyncio.sleep(0.05)
        print(f"rotor 3 off: altitude {min(heights):.3f}..{max(heights):.3f} m "
              f"(before {before:.3f} m)")
        assert max(abs(h - before) for h in heights) < 0.2, heights
        await bounded(failure.inject(FailureUnit.SYSTEM_MOTOR, FailureType.OK, 3), 10.0,
                      "restore motor 3")
        assert flight.fc.wait_for("rotor 3 healthy again", 2.0), flight.context()

    flight.run(check(), 60.0)


def test_mission_flies_through_every_waypoint(flight):
    flight.require("airborne", "test_arm_take_off_to_3_m_and_hold")
    flight.require("missions", "test_mission_uploads_downloads_and_clears")
    tel, mission = flight.telemetry, flight.mission
    items = square(flight.home)

    async def check():
        await bounded(mission.upload_mission(MissionPlan(items)), 20.0, "upload_mission")
        closest = [math.inf] * len(items)
        alt_there = [math.nan] * len(items)
        progress = []

        async def follow_position():
            async with contextlib.aclosing(tel.subscribe_position()) as positions:
                async for p in positions:
                    for k, it in enumerate(items):
                        d = horizontal_m(it.latitude_deg, it.longitude_deg,
                                         p.latitude_deg, p.longitude_deg)
                        if d < closest[k]:
                            closest[k], alt_there[k] = d, p.relative_altitude_m

        async def follow_progress():
            async with contextlib.aclosing(mission.subscribe_mission_progress()) as updates:
                async for mp in updates:
                    progress.append((mp.current, mp.total))
                    if mp.total == len(items) and mp.current == mp.total:
                        return

        track = asyncio.ensure_future(follow_position())
        done = asyncio.ensure_future(follow_progress())
        try:
            await bounded(mission.start_mission(), 10.0, "start_mission")
            await wait_until(tel.flight_mode, lambda m: m == FlightMode.MISSION, 5.0,
                             "flight mode MISSION", flight)
            try:
                await bounded(asyncio.shield(done), 120.0, "mission progress to the end")
            except AssertionError as e:
                raise AssertionError(f"{e}; progress {progress}{flight.context()}") from None
        finally:
            track.cancel()
            done.cancel()
            await asyncio.gather(track, done, return_exceptions=True)

        print(f"mission progress {progress}, closest approach {[round(d, 2) for d in closest]} m"
              f" at {[round(a, 2) for a in alt_there]} m")
        assert await bounded(mission.is_mission_finished(), 5.0, "is_mission_finished")
        currents = [c for c, _ in progress]
        assert currents == sorted(currents), progress
        assert set(range(1, len(items) + 1)) <= set(currents), progress
        for k in range(len(items)):
            assert closest[k] <= WAYPOINT_REACHED_M, (k, closest, progress)
            assert abs(alt_there[k] - TAKEOFF_ALT_M) <= 0.5, (k, alt_there)

    flight.run(check(), 180.0)


def test_land_and_disarm_on_the_ground(flight):
    flight.require("armed", "test_arm_take_off_to_3_m_and_hold")
    tel, action = flight.telemetry, flight.action

    async def check():
        await bounded(action.land(), 10.0, "land")
        await wait_until(tel.landed_state, lambda s: s == LandedState.ON_GROUND, 45.0,
                         "landed state ON_GROUND", flight)
        await wait_until(tel.armed, lambda a: a is False, 15.0, "disarmed after landing",
                         flight)
        pos = await bounded(tel.position(), 5.0, "position")
        assert abs(pos.relative_altitude_m) <= ALT_TOLERANCE_M, describe(pos)
        assert await bounded(tel.in_air(), 5.0, "in_air") is False

    flight.run(check(), 90.0)

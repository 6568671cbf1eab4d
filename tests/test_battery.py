"""The simulated battery pack (drain, floor, voltage, consumption) and its warning levels."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from numpy.testing import assert_allclose
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.battery import (
    DEFAULT_HYSTERESIS,
    LEVEL_CRITICAL,
    LEVEL_EMERGENCY,
    LEVEL_LOW,
    LEVEL_OK,
    BatteryMonitor,
    BatteryPack,
    BatteryState,
)
from autopilot.control.effectiveness import hover_speed
from autopilot.parameters import ParameterTable


@pytest.fixture(scope="module")
def table(paper_params) -> ParameterTable:
    return ParameterTable(paper_params)


@pytest.fixture(scope="module")
def drain_s(table) -> float:
    return table.get("SIM_BAT_DRAIN")


@pytest.fixture(scope="module")
def w_hover(paper_params) -> float:
    return hover_speed(paper_params.vehicle)


def pack(paper_params, drain_s, min_pct=0.0) -> BatteryPack:
    return BatteryPack.for_vehicle(paper_params.vehicle, drain_s, min_pct)


def fly(p: BatteryPack, omega, seconds: float, dt: float) -> BatteryState:
    steps = round(seconds / dt)
    assert steps * dt == pytest.approx(seconds)
    for _ in range(steps):
        state = p.update(omega, dt)
    return state


# ------------------------------------------------------------------ parameters

def test_the_shipped_tuning_is_px4s(table):
    assert table.get("SIM_BAT_DRAIN") == 1800.0
    assert table.get("SIM_BAT_MIN_PCT") == 50.0
    assert table.get("BAT_EMERGEN_THR") == pytest.approx(0.05)
    assert table.definition("BAT_EMERGEN_THR").below == "BAT_CRIT_THR"
    for name, lo, hi in (("SIM_BAT_DRAIN", 10.0, 36000.0), ("SIM_BAT_MIN_PCT", 0.0, 100.0)):
        d = table.definition(name)
        assert (d.type, d.min, d.max, d.apply) == ("REAL32", lo, hi, "immediate")


def test_the_emergency_threshold_stays_below_the_critical_one(paper_params):
    t = ParameterTable(paper_params)
    ok, now, why = t.set("BAT_EMERGEN_THR", 0.07)
    assert not ok and now == pytest.approx(0.05)
    assert why.startswith("must be below BAT_CRIT_THR")
    ok, _, why = t.set("BAT_CRIT_THR", 0.05)
    assert not ok and why.startswith("must be above BAT_EMERGEN_THR")


def test_the_shipped_pack(paper_params):
    b = paper_params.vehicle.battery
    assert (b.cells, b.capacity_mah, b.cell_full_v, b.cell_empty_v) == (4, 5000.0, 4.2, 3.5)
    assert b.internal_resistance_ohm == pytest.approx(4 * b.cell_internal_resistance_ohm)


# ------------------------------------------------------------------- draining

def test_hovering_half_the_drain_time_leaves_half(paper_params, drain_s, w_hover):
    p = pack(paper_params, drain_s)
    state = fly(p, [w_hover] * 8, drain_s / 2, 0.5)
    assert_allclose(state.remaining, 0.5, rtol=0, atol=1e-12)
    assert_allclose(state.consumed_energy_j, 0.5 * p.energy_full_j, rtol=1e-12)
    # one step of the same length drains the same
    p.reset()
    assert_allclose(p.update([w_hover] * 8, drain_s / 2).remaining, 0.5, atol=1e-12)


def test_hovering_the_drain_time_empties_the_pack(paper_params, drain_s, w_hover):
    p = pack(paper_params, drain_s)
    state = fly(p, [w_hover] * 8, drain_s, 1.0)
    assert_allclose(state.remaining, 0.0, atol=1e-12)
    assert_allclose(state.consumed_mah, paper_params.vehicle.battery.capacity_mah, rtol=1e-9)
    assert_allclose(state.voltage_v + state.current_a * 4 * 0.008, 4 * 3.5, rtol=1e-9)
    assert p.update([w_hover] * 8, 10.0).remaining == 0.0          # and stays empty


def test_the_hover_power_is_the_full_energy_over_the_drain_time(paper_params, drain_s):
    p = pack(paper_params, drain_s)
    b = paper_params.vehicle.battery
    energy = b.capacity_mah * 3.6 * b.cells * (b.cell_full_v + b.cell_empty_v) / 2
    assert_allclose(p.energy_full_j, energy, rtol=1e-12)               # 277.2 kJ = 77 Wh
    assert_allclose(p.hover_power_w, energy / drain_s, rtol=1e-12)     # 154 W at 1800 s
    # a realistic hover current for a 1.3 kg octorotor on 4S: about 9 A
    assert 8.0 < p.update([hover_speed(paper_params.vehicle)] * 8, 0.0).current_a < 10.0


@pytest.mark.parametrize("omega, share", [
    ([1.0] * 8, 1.0),
    ([2.0] * 8, 8.0),                               # power goes with the speed cubed
    ([1.0] + [0.0] * 7, 1.0 / 8),
    ([0.0] * 8, 0.0),
    ([-1.0] * 8, 1.0),                              # a reversed rotor draws power too
])
def test_power_is_proportional_to_the_sum_of_rotor_speeds_cubed(paper_params, drain_s, w_hover,
                                                                omega, share):
    p = pack(paper_params, drain_s)
    state = p.update(np.array(omega) * w_hover, 0.0)
    assert_allclose(state.power_w, share * p.hover_power_w, rtol=1e-12, atol=1e-12)
    assert state.remaining == 1.0                   # dt = 0 drains nothing


def test_twice_the_hover_speed_drains_eight_times_faster(paper_params, drain_s, w_hover):
    p = pack(paper_params, drain_s)
    state = fly(p, [2 * w_hover] * 8, drain_s / 16, 0.25)
    assert_allclose(state.remaining, 0.5, atol=1e-12)


def test_the_floor_holds(paper_params, table, drain_s, w_hover):
    p = pack(paper_params, drain_s, table.get("SIM_BAT_MIN_PCT"))
    state = fly(p, [w_hover] * 8, 3 * drain_s, 5.0)
    assert state.remaining == 0.5
    assert state.current_a > 0.0                   # the rotors still draw current ...
    consumed = state.consumed_mah
    later = fly(p, [w_hover] * 8, 600.0, 5.0)
    assert later.remaining == 0.5 and later.consumed_mah == consumed   # ... from a held pack


def test_the_floor_can_move_while_flying(paper_params, drain_s, w_hover):
    p = pack(paper_params, drain_s, 50.0)
    fly(p, [w_hover] * 8, drain_s, 5.0)
    p.set_tuning(drain_s, 20.0)                     # lower it: the pack drains further
    assert_allclose(fly(p, [w_hover] * 8, 0.1 * drain_s, 5.0).remaining, 0.4, atol=1e-9)
    p.set_tuning(drain_s, 80.0)                     # raise it: recharged to it, as in PX4
    assert p.update([w_hover] * 8, 0.01).remaining == 0.8
    p.set_tuning(drain_s / 2, 0.0)                  # a shorter drain time drains faster
    assert_allclose(fly(p, [w_hover] * 8, drain_s / 4, 1.0).remaining, 0.3, atol=1e-9)


def test_reset_fills_the_pack(paper_params, drain_s, w_hover):
    p = pack(paper_params, drain_s)
    fly(p, [w_hover] * 8, 100.0, 1.0)
    full = p.reset()
    assert full.remaining == 1.0 and full.consumed_mah == 0.0 and full.current_a == 0.0
    assert p.state == full


# ------------------------------------------------------------- voltage, charge

def test_voltages_follow_the_charge_and_the_internal_resistance(paper_params, drain_s, w_hover):
    b = paper_params.vehicle.battery
    p = pack(paper_params, drain_s)
    idle = p.update([0.0] * 8, 1.0)
    assert idle.cell_voltages_v == (b.cell_full_v,) * 4
    assert idle.voltage_v == pytest.approx(4 * b.cell_full_v)
    for _ in range(5):
        state = p.update([w_hover] * 8, drain_s / 10)
        s = p.charge_fraction(state.remaining)
        oc = b.cell_empty_v + s * (b.cell_full_v - b.cell_empty_v)
        assert_allclose(state.cell_voltages_v, [oc - state.current_a * 0.008] * 4, rtol=1e-12)
        assert_allclose(state.voltage_v, sum(state.cell_voltages_v), rtol=1e-12)
        assert_allclose(state.current_a * 4 * oc, state.power_w, rtol=1e-12)
        assert_allclose(state.consumed_mah, b.capacity_mah * (1 - s), rtol=1e-12)
    assert 3.5 < state.cell_voltages_v[0] < 4.2


def test_charge_fraction_inverts_the_energy_of_a_linear_cell(paper_params, drain_s):
    b = paper_params.vehicle.battery
    p = pack(paper_params, drain_s)
    v_e, dv = b.cell_empty_v, b.cell_full_v - b.cell_empty_v
    for s in np.linspace(0.0, 1.0, 11):
        energy = (v_e * s + dv * s * s / 2) / (v_e + dv / 2)
        assert_allclose(p.charge_fraction(energy), s, atol=1e-12)
    assert p.charge_fraction(0.5) > 0.5             # the first half of the energy comes at
    #                                                 the higher voltages


def test_consumed_charge_is_the_integral_of_the_current(paper_params, drain_s, w_hover):
    p = pack(paper_params, drain_s)
    dt, coulombs, energy = 1.0, 0.0, 0.0
    omega = [w_hover * 1.1] * 4 + [w_hover * 0.9] * 4
    after = p.update(omega, 0.0)                    # the current at the start
    for _ in range(round(0.8 * drain_s / dt)):
        before = after
        after = p.update(omega, dt)
        coulombs += 0.5 * (before.current_a + after.current_a) * dt     # trapezoid
        energy += after.power_w * dt
    assert_allclose(after.consumed_mah, coulombs / 3.6, rtol=2e-4)
    assert_allclose(after.consumed_energy_j, energy, rtol=1e-9)
    assert_allclose(after.time_remaining_s, after.remaining * p.energy_full_j / after.power_w)


def test_bad_inputs_drain_nothing_and_never_make_nan(paper_params, drain_s, w_hover):
    p = pack(paper_params, drain_s)
    for omega, dt in ((None, 1.0), (5.0, 1.0), ([math.nan] * 8, 1.0), ([math.inf] * 8, 1.0),
                      (["x"] * 8, 1.0), ([w_hover] * 8, math.nan), ([w_hover] * 8, -1.0),
                      ([w_hover] * 8, math.inf)):
        state = p.update(omega, dt)
        assert state.remaining == 1.0, (omega, dt)
        for f in dataclasses.fields(state):
            value = getattr(state, f.name)
            for v in (value if isinstance(value, tuple) else (value,)):
                assert not math.isnan(v), (f.name, omega, dt)
    half = p.update([w_hover, math.nan, w_hover, w_hover, w_hover, w_hover, w_hover, w_hover],
                    0.0)
    assert_allclose(half.power_w, 7 / 8 * p.hover_power_w)      # the bad rotor counts 0


@pytest.mark.parametrize("drain, pct", [(0.0, 50.0), (-1.0, 50.0), (math.nan, 50.0),
                                        (math.inf, 50.0), (1800.0, -1.0), (1800.0, 101.0),
                                        (1800.0, math.nan)])
def test_bad_tuning_is_refused(paper_params, drain, pct):
    with pytest.raises(ValueError):
        BatteryPack.for_vehicle(paper_params.vehicle, drain, pct)


def test_the_state_is_frozen(paper_params, drain_s):
    state = pack(paper_params, drain_s).state
    with pytest.raises(dataclasses.FrozenInstanceError):
        state.remaining = 0.2
    assert state.cells == 4


# ------------------------------------------------------------------- monitor

@pytest.fixture
def monitor(table) -> BatteryMonitor:
    return BatteryMonitor(table.get("BAT_LOW_THR"), table.get("BAT_CRIT_THR"),
                          table.get("BAT_EMERGEN_THR"))


def test_levels_fire_once_each_on_the_way_down(monitor):
    events = []
    for permille in range(1000, -1, -1):
        event = monitor.update(permille / 1000)
        if event is not None:
            events.append(event)
    assert [e.level for e in events] == [LEVEL_LOW, LEVEL_CRITICAL, LEVEL_EMERGENCY]
    assert [e.previous for e in events] == [LEVEL_OK, LEVEL_LOW, LEVEL_CRITICAL]
    assert [e.remaining for e in events] == pytest.approx([0.149, 0.069, 0.049])
    assert [e.severity for e in events] == [mavlink.MAV_SEVERITY_WARNING,
                                            mavlink.MAV_SEVERITY_CRITICAL,
                                            mavlink.MAV_SEVERITY_EMERGENCY]
    assert [e.text for e in events] == ["Low battery level: 15% remaining",
                                        "Critical battery level: 7% remaining",
                                        "Emergency battery level: 5% remaining"]
    assert all(len(e.text) <= 50 for e in events)
    assert monitor.level == LEVEL_EMERGENCY == mavlink.MAV_BATTERY_CHARGE_STATE_EMERGENCY


def test_a_noisy_value_does_not_flap(monitor):
    rng = np.random.default_rng(1)
    noise = rng.uniform(-0.9, 0.9, 5000) * DEFAULT_HYSTERESIS
    events = [e for e in (monitor.update(0.15 + n) for n in noise) if e is not None]
    assert len(events) == 1 and events[0].level == LEVEL_LOW
    assert monitor.level == LEVEL_LOW


def test_the_level_recovers_only_past_the_hysteresis_and_can_fire_again(monitor):
    assert monitor.update(0.10).level == LEVEL_LOW
    assert monitor.update(0.16) is None and monitor.level == LEVEL_LOW
    assert monitor.update(0.169) is None and monitor.level == LEVEL_LOW
    assert monitor.update(0.17) is None and monitor.level == LEVEL_OK     # 0.15 + 0.02
    assert monitor.update(0.14).level == LEVEL_LOW                        # a real new drop


def test_a_jump_reports_the_worst_level_once(monitor):
    event = monitor.update(0.01)
    assert (event.level, event.previous) == (LEVEL_EMERGENCY, LEVEL_OK)
    assert monitor.update(0.0) is None
    # partial recovery: emergency -> critical, never an event on the way up
    assert monitor.update(0.08) is None and monitor.level == LEVEL_CRITICAL
    assert monitor.update(0.2) is None and monitor.level == LEVEL_OK


def test_thresholds_are_compared_strictly_as_px4_does(monitor):
    assert monitor.update(0.15) is None and monitor.level == LEVEL_OK
    assert monitor.update(0.1499).level == LEVEL_LOW


def test_non_finite_values_change_nothing(monitor):
    for value in (math.nan, math.inf, -math.inf, None, "0.1"):
        assert monitor.update(value) is None
    assert monitor.level == LEVEL_OK


def test_thresholds_can_change_and_are_validated(monitor):
    monitor.set_thresholds(0.3, 0.2, 0.1)
    assert monitor.update(0.25).level == LEVEL_LOW
    for bad in ((0.1, 0.2, 0.05), (0.3, 0.2, 0.2), (1.5, 0.2, 0.1), (0.3, 0.2, -0.1),
                (math.nan, 0.2, 0.1)):
        with pytest.raises(ValueError):
            monitor.set_thresholds(*bad)
    with pytest.raises(ValueError):
        BatteryMonitor(0.15, 0.07, 0.05, hysteresis=-0.01)
    monitor.reset()
    assert monitor.level == LEVEL_OK


def test_with_the_default_floor_a_long_flight_never_warns(paper_params, table, drain_s, w_hover,
                                                          monitor):
    p = pack(paper_params, drain_s, table.get("SIM_BAT_MIN_PCT"))
    events = [monitor.update(p.update([w_hover] * 8, 10.0).remaining)
              for _ in range(round(4 * drain_s / 10))]
    assert events == [None] * len(events)


def test_without_a_floor_a_hover_warns_at_the_thresholds(paper_params, drain_s, w_hover,
                                                         monitor):
    p = pack(paper_params, drain_s, 0.0)
    seen = {}
    t = 0.0
    while t < drain_s:
        t += 1.0
        event = monitor.update(p.update([w_hover] * 8, 1.0).remaining)
        if event is not None:
            seen[event.level] = t
    # remaining falls linearly at hover: below 0.15 at 85 % of the drain time, and so on
    assert seen == {LEVEL_LOW: pytest.approx(0.85 * drain_s, abs=1.0),
                    LEVEL_CRITICAL: pytest.approx(0.93 * drain_s, abs=1.0),
                    LEVEL_EMERGENCY: pytest.approx(0.95 * drain_s, abs=1.0)}

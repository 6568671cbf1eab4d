"""The rotor-speed FDI (paper §4.1, SPEC §9): step faults, latency, noise, holding."""

import math

import numpy as np
import pytest

from autopilot.control.fdi import RotorSpeedFdi

DT = 0.0025
HOVER = 225.5628


def lagged_rotor(omega, target, tau, dt=DT):
    """The plant's exact first-order lag over one period."""
    if tau == 0.0:
        return target
    a = math.exp(-dt / tau)
    return a * omega + (1 - a) * target


def run(fdi, steps, tau, w_true, noise=0.0, seed=0, cmd=HOVER, start=None):
    """Drive the FDI with a constant command and a rotor model; returns the w history."""
    rng = np.random.default_rng(seed)
    omega = list(start) if start is not None else [cmd] * 8
    history = []
    for k in range(steps):
        w = w_true(k)
        omega = [lagged_rotor(o, math.sqrt(wi) * cmd, tau) for o, wi in zip(omega, w)]
        meas = [o + noise * rng.normal() for o in omega]
        history.append(fdi.update(meas, [cmd] * 8, DT))
    return np.array(history), omega


def test_healthy_rotors_read_one(paper_params):
    fdi = RotorSpeedFdi(paper_params.controller.fdi, 0.0)
    hist, _ = run(fdi, 100, 0.0, lambda k: [1.0] * 8)
    assert np.all(hist == 1.0)


@pytest.mark.parametrize("w_fault", [0.0, 0.25, 0.5])
def test_step_fault_without_lag_is_seen_in_one_sample(paper_params, w_fault):
    fdi = RotorSpeedFdi(paper_params.controller.fdi, 0.0)
    fault_at = 40
    hist, _ = run(fdi, 80, 0.0, lambda k: [w_fault if (i == 2 and k >= fault_at) else 1.0
                                           for i in range(8)])
    assert np.all(hist[:fault_at, 2] == 1.0)
    assert hist[fault_at, 2] == pytest.approx(w_fault, abs=1e-12)
    assert np.all(hist[:, [0, 1, 3, 4, 5, 6, 7]] == 1.0)


@pytest.mark.parametrize("w_fault", [0.0, 0.5])
def test_step_fault_through_motor_lag_and_noise(realistic_params, w_fault):
    """30 ms lag and 1 rad/s noise, 30 seeds: inverting the motor model sees the fault
    within a few samples (the lagged speed itself takes ~35 ms to show a total failure),
    and the estimate settles on the true value."""
    tau = realistic_params.vehicle.motor_time_constant_s
    fault_at = 400
    detect, settle = [], []
    for seed in range(30):
        fdi = RotorSpeedFdi(realistic_params.controller.fdi, tau)
        hist, _ = run(fdi, 800, tau, lambda k: [w_fault if (i == 4 and k >= fault_at) else 1.0
                                                for i in range(8)], noise=1.0, seed=seed)
        w = hist[fault_at:, 4]
        detect.append(np.flatnonzero(w < realistic_params.controller.fdi.degraded_below)[0])
        settle.append(np.flatnonzero(np.abs(w - w_fault) <= 0.05)[0])
        assert abs(np.mean(w[200:]) - w_fault) <= 0.02          # after the transient
        assert np.max(np.abs(w[200:] - w_fault)) <= 0.05
        assert np.all(hist[:fault_at, 4] > 0.9)                 # quiet before the fault
    assert max(detect) <= 3                                     # 7.5 ms
    assert np.median(settle) <= 2 and max(settle) <= 12         # 5 ms typical, 30 ms worst


def test_no_false_alarm_under_noise_for_a_whole_flight(realistic_params):
    """95 s at 400 Hz of healthy rotors with 1 rad/s noise and 30 ms lag."""
    tau = realistic_params.vehicle.motor_time_constant_s
    fdi = RotorSpeedFdi(realistic_params.controller.fdi, tau)
    hist, _ = run(fdi, 38000, tau, lambda k: [1.0] * 8, noise=1.0, seed=11)
    assert np.min(hist) > realistic_params.controller.fdi.degraded_below
    assert np.min(hist) > 0.9
    assert fdi.changes == 0


def test_restore_returns_the_estimate_to_one(realistic_params):
    tau = realistic_params.vehicle.motor_time_constant_s
    fdi = RotorSpeedFdi(realistic_params.controller.fdi, tau)
    hist, _ = run(fdi, 1200, tau, lambda k: [0.5 if (i == 0 and 200 <= k < 600) else 1.0
                                             for i in range(8)], noise=1.0, seed=2)
    assert abs(hist[590, 0] - 0.5) <= 0.05
    assert np.min(hist[1000:, 0]) >= 0.95


def test_estimate_held_when_the_command_is_too_small(paper_params):
    fdi = RotorSpeedFdi(paper_params.controller.fdi, 0.0)
    slow = paper_params.controller.fdi.min_expected_speed * 0.5
    w = fdi.update([0.0] * 8, [slow] * 8, DT)     # rotors read 0 but were told almost nothing
    assert w == (1.0,) * 8
    # then told to hover: rotor 1 stays at 0.  Until the slow command has left the window
    # of late commands, that could be the command not having reached it yet ...
    window = math.ceil(paper_params.controller.fdi.max_command_delay_s / DT)
    for _ in range(window):
        w = fdi.update([0.0] + [HOVER] * 7, [HOVER] * 8, DT)
        assert w[0] == 1.0
    # ... after that it is a failure, at once
    w = fdi.update([0.0] + [HOVER] * 7, [HOVER] * 8, DT)
    assert w[0] == 0.0


def test_reset_forgets(paper_params):
    fdi = RotorSpeedFdi(paper_params.controller.fdi, 0.0)
    fdi.update([0.0] * 8, [HOVER] * 8, DT)
    assert fdi.w == (0.0,) * 8
    fdi.reset()
    assert fdi.w == (1.0,) * 8


def spin_up(fdi, tau, delay_periods, steps=200, noise=1.0, w_true=1.0, seed=4):
    """From rest, a step command to the hover speed that reaches the rotors
    ``delay_periods`` late (a loaded machine, a slow link); returns the w history."""
    rng = np.random.default_rng(seed)
    omega = [0.0] * 8
    applied = [[0.0] * 8] * delay_periods      # what reaches the rotors, late
    previous = [0.0] * 8                        # at rest the rotors were told 0
    history = []
    for _ in range(steps):
        cmd = [HOVER] * 8
        applied.append(cmd)
        in_effect = applied.pop(0)
        omega = [lagged_rotor(o, math.sqrt(w_true) * c, tau) for o, c in zip(omega, in_effect)]
        # the FDI gets the command of the period just flown, as the core passes it
        history.append(fdi.update([abs(o + noise * rng.normal()) for o in omega], previous,
                                  DT))
        previous = cmd
    return np.array(history)


@pytest.mark.parametrize("delay_periods", [1, 2, 4, 8])
def test_a_command_that_takes_effect_late_is_not_a_failure(realistic_params, delay_periods):
    fdi = RotorSpeedFdi(realistic_params.controller.fdi, 0.030)
    hist = spin_up(fdi, 0.030, delay_periods)
    assert hist.min() > 0.9, (delay_periods, hist.min(axis=0))
    assert fdi.changes == 0


def test_a_rotor_dead_from_the_start_is_still_found_through_the_delay_allowance(
        realistic_params):
    fdi = RotorSpeedFdi(realistic_params.controller.fdi, 0.030)
    hist = spin_up(fdi, 0.030, 2, w_true=0.0)
    allowance = realistic_params.controller.fdi.max_command_delay_s
    settled = int(round(allowance / DT)) + 20
    assert np.all(hist[settled:] <= 0.05)

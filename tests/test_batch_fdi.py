"""The batched FDI against the scalar one, flight by flight and period by period."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from autopilot.control.batch_fdi import BatchedRotorSpeedFdi
from autopilot.control.fdi import MAX_RUN, RotorSpeedFdi
from octo_common.params import load_params

PERIOD = 0.0025


def rotor_speeds(n_flights: int, steps: int, tau: float, noise_std: float, seed: int):
    """Commands and the speeds a lagging rotor reaches with faults (each flight its own:
    a rotor off, one at half effectiveness, one restored), with noise; command steps and
    a spin-up from rest exercise the late-command window."""
    rng = np.random.default_rng(seed)
    a = math.exp(-PERIOD / tau) if tau > 0.0 else 0.0
    cmd = np.full((steps, 8, n_flights), 300.0)
    cmd[:40] = np.linspace(0.0, 300.0, 40)[:, None, None]          # spin-up from rest
    for j in range(n_flights):
        for start in rng.integers(100, steps - 50, 4):
            cmd[start:start + int(rng.integers(5, 40)), :, j] *= rng.uniform(0.8, 1.2, 8)
    eta = np.ones((steps, 8, n_flights))
    for j in range(n_flights):
        rotor, when = int(rng.integers(0, 8)), int(rng.integers(200, steps // 2))
        eta[when:, rotor, j] = [0.0, 0.5, 0.7][j % 3]
        if j % 3 == 2:
            eta[when + 150:, rotor, j] = 1.0                         # restored
    omega = np.zeros((steps, 8, n_flights))
    for s in range(1, steps):
        omega[s] = a * omega[s - 1] + (1.0 - a) * eta[s - 1] * cmd[s - 1]
    meas = np.maximum(0.0, omega + rng.normal(0.0, noise_std, omega.shape))
    return cmd, meas


@pytest.mark.parametrize("profile,noise_std", [("paper", 0.0), ("realistic", 1.0)])
def test_the_batch_estimates_each_flight_as_the_scalar_fdi(profile, noise_std):
    params = load_params(profile=profile)
    fdi_params, tau = params.controller.fdi, params.vehicle.motor_time_constant_s
    n, steps = 9, 900
    cmd, meas = rotor_speeds(n, steps, tau, noise_std, seed=4)
    scalar = [RotorSpeedFdi(fdi_params, tau, command_period_s=PERIOD) for _ in range(n)]
    batch = BatchedRotorSpeedFdi(fdi_params, tau, n, PERIOD)
    lost = {30, 31, 500}                       # periods without a measurement
    for s in range(1, steps):
        if s in lost:
            batch.add_command(cmd[s - 1])
            for j, f in enumerate(scalar):
                f.add_command(tuple(cmd[s - 1, :, j]))
            continue
        w = batch.update(meas[s], cmd[s - 1], PERIOD)
        for j, f in enumerate(scalar):
            assert_allclose(w[:, j], f.update(tuple(meas[s, :, j]), tuple(cmd[s - 1, :, j]),
                                              PERIOD), rtol=0, atol=1e-12, err_msg=f"{s} {j}")
    changes = [f.changes for f in scalar]
    assert list(batch.changes) == changes and sum(changes) >= n     # every fault detected
    assert np.min(batch.w) < 0.01                                   # a rotor off, seen


def test_reset_forgets_everything():
    params = load_params(profile="realistic")
    batch = BatchedRotorSpeedFdi(params.controller.fdi, params.vehicle.motor_time_constant_s,
                                 3, PERIOD)
    cmd, meas = rotor_speeds(3, 600, params.vehicle.motor_time_constant_s, 1.0, seed=1)
    for s in range(1, 600):
        batch.update(meas[s], cmd[s - 1], PERIOD)
    assert np.min(batch.w) < 0.9
    batch.reset()
    assert np.all(batch.w == 1.0) and np.all(batch.changes == 0)


def test_a_run_longer_than_max_run_drops_its_oldest_samples_as_the_scalar_list():
    """A slow decline of one rotor keeps its CUSUM growing past MAX_RUN samples before the
    alarm: the batch keeps the last MAX_RUN, as the scalar estimator's list, so the
    post-change means and the estimates agree; flights 1 and 2 decline at other rates."""
    params = load_params(profile="paper")
    fdi_params, tau = params.controller.fdi, params.vehicle.motor_time_constant_s
    slopes = (5e-5, 1e-4, 0.0)
    scalar = [RotorSpeedFdi(fdi_params, tau, command_period_s=PERIOD) for _ in slopes]
    batch = BatchedRotorSpeedFdi(fdi_params, tau, len(slopes), PERIOD)
    cmd = np.full((8, len(slopes)), 300.0)
    longest = 0
    for s in range(1500):
        meas = cmd.copy()
        meas[3] = 300.0 * (1.0 - np.array(slopes) * s)
        w = batch.update(meas, cmd, PERIOD)
        longest = max(longest, *(len(run) for j in range(len(slopes))
                                 for rotor in batch.state_of(j).runs for run in rotor))
        for j, f in enumerate(scalar):
            assert_allclose(w[:, j], f.update(tuple(meas[:, j]), tuple(cmd[:, j]), PERIOD),
                            rtol=0, atol=1e-12, err_msg=f"{s} {j}")
    assert longest == MAX_RUN
    assert list(batch.changes) == [f.changes for f in scalar] and batch.changes[0] > 0

"""The batched plant against the scalar plant, flight by flight and step by step."""

from __future__ import annotations

import dataclasses
import math
from collections import deque

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from octo_common.params import load_params
from octo_common.scenario import FaultEvent
from sim_bridge.batch.plant import NOISE_BLOCK, BatchedPlant
from sim_bridge.plant import OctorotorPlant
from sim_bridge.tumbling import TUMBLING_COS_THETA

PERIOD = 0.0025


def flights_of(profile: str, n: int, *, ground: bool):
    """``n`` different flights: model error, gust power, noise and seed vary."""
    params = load_params(profile=profile)
    rng = np.random.default_rng(3)
    vehicles, plants, seeds = [], [], []
    for i in range(n):
        scale = rng.uniform(0.8, 1.2, 4)
        vehicles.append(params.vehicle.scaled(*scale))
        plant = params.plant
        plants.append(dataclasses.replace(
            plant, ground=ground, rotor_speed_noise_std=float(i % 3) * 0.5,
            gusts=dataclasses.replace(plant.gusts, enabled=i % 4 != 3,
                                      power=float(rng.uniform(0.5e-3, 2e-3)))))
        seeds.append(100 + i)
    return vehicles, plants, seeds


def fly_both(profile: str, n: int, steps: int, *, ground: bool, commands, faults=()):
    """Fly ``n`` scalar plants and one batch of them; ``commands(k, states, batch)`` gives
    the ``(8, N)`` commands from the ``(12, N)`` states (each side its own).  Yields the
    step, the scalar plants and the batch after each step."""
    vehicles, plants, seeds = flights_of(profile, n, ground=ground)
    start = [(0.0, 0.0, -5.0 if ground else 0.0)] * n
    scalar = [OctorotorPlant(v, p, seed=s, initial_position=x0)
              for v, p, s, x0 in zip(vehicles, plants, seeds, start)]
    batch = BatchedPlant(vehicles, plants, seeds, start)
    for k in range(steps):
        for flight, step, fault in faults:
            if step == k:
                scalar[flight].apply_fault(fault)
                batch.apply_fault(flight, fault)
        meas = batch.measured_rotor_speeds()
        for j, pl in enumerate(scalar):
            # the same noise draws on speeds equal to an ulp (the motor lag's sums)
            assert_allclose(meas[:, j], pl.measured_rotor_speeds(), rtol=0, atol=1e-9)
        scalar_cmd = commands(k, np.array([pl.state for pl in scalar]).T, batch)
        for j, pl in enumerate(scalar):
            pl.advance(scalar_cmd[:, j], PERIOD)
        batch.advance(commands(k, batch.X, batch), PERIOD)
        yield k, scalar, batch


def hover_speeds(batch) -> np.ndarray:
    """Each flight's hover speed, sqrt(g / (8 k_t)), from its plant's constants."""
    constants = [plant.constants for plant in batch.flights]
    g = np.array([c.g for c in constants])
    k_t = np.array([c.k_t for c in constants])
    return np.sqrt(g / (8.0 * k_t))


def held_level(noise, vehicle):
    """Hover speeds with noise, and a PD on roll, pitch and yaw rate that keeps each
    flight level (the plant is unstable in open loop: a tumble would make any two
    integrations part)."""
    roll = np.array(vehicle.roll_signs, dtype=float)[:, None]
    pitch = np.array(vehicle.pitch_signs, dtype=float)[:, None]
    yaw = np.array(vehicle.yaw_signs, dtype=float)[:, None]

    def commands(k, X, batch):
        hover = hover_speeds(batch)
        level = (roll * (-0.3 * X[3] - 0.05 * X[9]) + pitch * (-0.3 * X[4] - 0.05 * X[10])
                 + yaw * (-0.05 * X[11]))
        return hover[None, :] * (1.0 + noise[k % len(noise)] + level)
    return commands


@pytest.mark.parametrize("profile", ["paper", "realistic"])
def test_a_batch_flies_each_flight_as_the_scalar_plant(profile):
    """Model error, gusts, noise, faults of every kind: every state of every flight
    within 1e-12 of the scalar plant's over 2000 steps (5 s)."""
    rng = np.random.default_rng(0)
    noise = rng.normal(0.0, 0.01, (400, 8, 1))
    faults = [(0, 400, FaultEvent(1.0, 2, "effectiveness", 0.0)),
              (1, 500, FaultEvent(1.25, 5, "effectiveness", 0.5)),
              (2, 600, FaultEvent(1.5, 3, "stuck", 0.0)),
              (2, 1200, FaultEvent(3.0, 3, "restore", 1.0))]
    vehicle = load_params(profile=profile).vehicle
    _, scalar, batch = deque(fly_both(profile, 6, 2000, ground=False,
                                      commands=held_level(noise, vehicle), faults=faults),
                             maxlen=1)[0]
    for j, pl in enumerate(scalar):
        assert_allclose(batch.X[:, j], pl.state, rtol=0, atol=1e-12)
        assert_allclose(batch.omega[:, j], pl.omega, rtol=0, atol=1e-12)
        assert_array_equal(batch.w[:, j], pl.effectiveness)
    assert batch.t == pytest.approx(5.0)
    assert 2000 > NOISE_BLOCK                   # the noise was drawn ahead more than once


def test_touchdown_and_tumbling_in_a_batch():
    """With a ground: one flight falls with its motors off and lands (its impact speed),
    one rolls past 80 degrees and falls, one hovers, and one pitches past the scalar
    plant's tumbling limit (integrated on a quaternion) and falls."""
    pitch = np.array(load_params(profile="paper").vehicle.pitch_signs)

    def commands(k, X, batch):
        hover = hover_speeds(batch)
        cmd = np.tile(hover, (8, 1))
        cmd[:, 0] = 0.0                                   # motors off: falls 5 m
        if k < 200:                                       # a hard roll
            cmd[:4, 1] *= 1.3
            cmd[4:, 1] *= 0.2
        if k < 120:                                       # a hard pitch: tumbles
            cmd[:, 3] *= np.where(pitch > 0, 1.3, 0.2)
        return cmd
    rolled = tumbled = False
    for _, scalar, batch in fly_both("paper", 4, 1600, ground=True, commands=commands):
        rolled = rolled or abs(batch.X[3, 1]) > np.radians(80.0)
        tumbled = tumbled or math.cos(scalar[3].state[4]) < TUMBLING_COS_THETA
        for j, pl in enumerate(scalar):
            assert_allclose(batch.X[:, j], pl.state, rtol=0, atol=1e-9)
            assert bool(batch.on_ground[j]) == pl.on_ground
    assert rolled and tumbled
    assert batch.on_ground[0] and scalar[0].last_impact_speed > 9.0
    assert batch.last_impact_speed[0] == pytest.approx(scalar[0].last_impact_speed, abs=1e-9)
    assert batch.last_impact_t[0] == pytest.approx(scalar[0].last_impact_t, abs=1e-12)
    assert not batch.on_ground[2] and np.isnan(batch.last_impact_speed[2])


def test_bad_commands_and_mismatched_flights_are_refused():
    vehicles, plants, seeds = flights_of("paper", 2, ground=False)
    batch = BatchedPlant(vehicles, plants, seeds)
    with pytest.raises(ValueError, match="shape"):
        batch.advance(np.zeros((8, 3)), PERIOD)
    cmd = np.full((8, 2), 300.0)
    cmd[4, 1] = np.nan
    with pytest.raises(ValueError, match="flight 1"):
        batch.advance(cmd, PERIOD)
    assert batch.t == 0.0
    other = dataclasses.replace(plants[1], rate_hz=2000.0)
    with pytest.raises(ValueError, match="rate"):
        BatchedPlant(vehicles, [plants[0], other], seeds)
    with pytest.raises(ValueError, match="at least one"):
        BatchedPlant([], [], [])

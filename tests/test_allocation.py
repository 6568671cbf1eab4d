"""Effectiveness-weighted allocation (eq. 42) and its singularity guard (SPEC §6)."""

import itertools

import numpy as np
import pytest
from numpy.testing import assert_allclose

from autopilot.control.allocation import (
    EffectivenessWeightedAllocator,
    relative_min_eigenvalue,
    weighted_pseudo_inverse,
)
from autopilot.control.effectiveness import hover_speed, trim_virtual_control, virtual_input_matrix

PAIRS = [(1, 2), (3, 4), (5, 6), (7, 8)]


@pytest.fixture(scope="module")
def B2(paper_params):
    return virtual_input_matrix(paper_params.vehicle)


def allocator_for(params, B2):
    v = params.vehicle
    return EffectivenessWeightedAllocator(B2, v.omega_min, v.omega_max,
                                          params.controller.allocation.min_relative_eigenvalue)


def test_healthy_pseudo_inverse_is_the_whole_expected_matrix(B2):
    # the rows of B2 are orthogonal, so B2^+ = B2^T diag(1 / |row_j|^2)
    expected = np.column_stack([B2[j] / (B2[j] @ B2[j]) for j in range(4)])
    assert_allclose(weighted_pseudo_inverse(B2, np.ones(8)), expected, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("seed", range(20))
def test_delivers_nu_for_random_admissible_W(B2, seed):
    rng = np.random.default_rng(seed)
    w = rng.uniform(0.0, 1.0, size=8)
    for a, _ in PAIRS:        # admissible: each pair keeps some effectiveness
        w[a - 1] = max(w[a - 1], 0.3)
    nu = rng.normal(size=4) * [2.0, 5.0, 5.0, 1.0]
    u = weighted_pseudo_inverse(B2, w) @ nu
    assert_allclose(B2 @ (w * u), nu, atol=1e-9)     # B2 W u = nu


@pytest.mark.parametrize("failed", [(2, 4, 6, 8), (1, 4, 6, 7), (1, 3, 5, 7), (2, 3, 5, 8)])
def test_four_failures_keep_full_authority(paper_params, B2, failed):
    alloc = allocator_for(paper_params, B2)
    w = np.ones(8)
    w[[f - 1 for f in failed]] = 0.0
    nu = trim_virtual_control(paper_params.vehicle)
    out = alloc.allocate(nu, tuple(w))
    assert out.authority == "full"
    omega = np.array(out.omega_cmd)
    assert_allclose(omega[[f - 1 for f in failed]], 0.0)
    # the healthy rotors carry the hover thrust of the failed ones
    assert_allclose(B2 @ (w * omega**2), nu, atol=1e-9)
    assert_allclose(omega[w > 0], np.sqrt(2) * hover_speed(paper_params.vehicle), rtol=1e-9)


@pytest.mark.parametrize("pair", PAIRS)
def test_losing_a_pair_is_detected_as_singular(paper_params, B2, pair):
    w = np.ones(8)
    w[[pair[0] - 1, pair[1] - 1]] = 0.0
    assert relative_min_eigenvalue(B2, w) < 1e-12
    alloc = allocator_for(paper_params, B2)
    out = alloc.allocate(trim_virtual_control(paper_params.vehicle) + [0, 0.5, -0.5, 0.2],
                         tuple(w))
    assert out.authority == "no_yaw"
    assert np.all(np.isfinite(out.omega_cmd))
    assert min(out.omega_cmd) >= 0.0
    assert max(out.omega_cmd) <= paper_params.vehicle.omega_max


def test_every_subset_of_failures_gives_finite_bounded_commands(paper_params, B2):
    alloc = allocator_for(paper_params, B2)
    nu = trim_virtual_control(paper_params.vehicle) + [1.0, 3.0, -3.0, 0.5]
    for k in range(0, 9):
        for failed in itertools.combinations(range(8), k):
            w = np.ones(8)
            w[list(failed)] = 0.0
            out = alloc.allocate(nu, tuple(w))
            omega = np.array(out.omega_cmd)
            assert np.all(np.isfinite(omega)) and np.all(omega >= 0.0)
            assert np.all(omega <= paper_params.vehicle.omega_max)
            assert np.all(omega[list(failed)] == 0.0)
            singular = any(w[a - 1] == 0 and w[b - 1] == 0 for a, b in PAIRS)
            assert (out.authority != "full") == singular, failed
    out = alloc.allocate(nu, (0.0,) * 8)
    assert out.authority == "none" and out.omega_cmd == (0.0,) * 8


def test_saturation_is_reported_and_clipped(paper_params, B2):
    alloc = allocator_for(paper_params, B2)
    big = np.array([-80.0, 0, 0, 0])        # eight g of climb demand
    out = alloc.allocate(big, (1.0,) * 8)
    assert out.saturated
    assert_allclose(out.omega_cmd, paper_params.vehicle.omega_max)
    out = alloc.allocate(trim_virtual_control(paper_params.vehicle), (1.0,) * 8)
    assert not out.saturated


def test_matrix_recomputed_only_when_W_changes(paper_params, B2):
    alloc = allocator_for(paper_params, B2)
    nu = trim_virtual_control(paper_params.vehicle)
    alloc.allocate(nu, (1.0,) * 8)
    first = alloc._matrix
    alloc.allocate(nu, (1.0,) * 8)
    assert alloc._matrix is first
    alloc.allocate(nu, (0.5,) + (1.0,) * 7)
    assert alloc._matrix is not first

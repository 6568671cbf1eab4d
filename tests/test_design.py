"""The sliding-surface design (SPEC §5, §7): poles, gains, the design model."""

import json
import subprocess
import sys

import numpy as np
from numpy.testing import assert_allclose

from autopilot.control.effectiveness import (
    design_model,
    hover_speed,
    rotor_map,
    virtual_input_matrix,
)
from autopilot.control.sliding_surface import (
    augmented_system,
    design_controller,
    quadratic_optimal_surface,
)

PAPER_POLES = sorted([complex(-1.3532, 1.1537), complex(-1.3532, -1.1537)]
                     + [complex(-2.2913, 2.1794), complex(-2.2913, -2.1794)] * 3,
                     key=lambda p: (-p.real, abs(p.imag), p.imag))


def test_reduced_order_poles_match_the_paper(paper_params):
    design = design_controller(paper_params.vehicle, paper_params.controller)
    assert_allclose(design.sorted_poles(), PAPER_POLES, atol=1e-4)


def test_hover_speed(paper_params):
    assert abs(hover_speed(paper_params.vehicle) - 225.5628) < 1e-4


def test_rotor_map_is_eq5(paper_params):
    v = paper_params.vehicle
    b, d, bl = v.b, v.d, v.b * v.L * np.cos(np.pi / 8)
    expected = np.array([
        [b, b, b, b, b, b, b, b],
        [0, 0, -bl, -bl, 0, 0, bl, bl],
        [bl, bl, 0, 0, -bl, -bl, 0, 0],
        [-d, -d, d, d, -d, -d, d, d],
    ])
    assert_allclose(rotor_map(v), expected, rtol=1e-12)
    B2 = virtual_input_matrix(v)
    scale = np.diag([-1 / v.mass, 1 / v.Ixx, 1 / v.Iyy, 1 / v.Izz])
    assert_allclose(B2, scale @ expected, rtol=1e-12)
    # hover: all rotors at the hover speed give nu = [-g, 0, 0, 0]
    u = np.full(8, hover_speed(v) ** 2)
    assert_allclose(B2 @ u, [-v.g, 0, 0, 0], atol=1e-12)


def test_design_model_matrices():
    A, B_v = design_model()
    expected_A = np.block([[np.zeros((4, 4)), np.eye(4)], [np.zeros((4, 4)), np.zeros((4, 4))]])
    assert_allclose(A, expected_A)
    assert_allclose(B_v, np.vstack([np.zeros((4, 4)), np.eye(4)]))
    sys_a = augmented_system(A, B_v)
    C_c = np.hstack([np.eye(4), np.zeros((4, 4))])
    assert_allclose(sys_a.A_a, np.block([[np.zeros((4, 4)), -C_c], [np.zeros((8, 4)), A]]))
    assert_allclose(sys_a.B_c, np.vstack([np.eye(4), np.zeros((8, 4))]))


def test_surface_is_computed_from_Q_not_fixed(paper_params):
    A, B_v = design_model()
    sys_a = augmented_system(A, B_v)
    q = np.array(paper_params.controller.sliding_mode.Q_diag)
    base = quadratic_optimal_surface(sys_a.A_a, sys_a.B_a, np.diag(q))
    q2 = q.copy()
    q2[0] = 40.0          # heavier integral weight on z
    other = quadratic_optimal_surface(sys_a.A_a, sys_a.B_a, np.diag(q2))
    assert not np.allclose(base.M, other.M)
    # double-integrator channel xc' = -y, y' = u with weights (q, 1, 1):
    # s^2 + sqrt(1 + 2 sqrt(q)) s + sqrt(q)
    expected = np.roots([1.0, np.sqrt(1 + 2 * np.sqrt(40.0)), np.sqrt(40.0)])
    for root in expected:
        assert np.min(np.abs(other.poles - root)) < 1e-9
    # the Riccati solution is symmetric positive definite
    assert_allclose(base.P, base.P.T, atol=1e-12)
    assert np.min(np.linalg.eigvalsh(base.P)) > 0


def test_linear_gains_give_the_reaching_dynamics(paper_params):
    """With v = L_a x_a + L_c y_c: s_dot = S_a (A_a x_a + B_a v + B_c y_c) = Phi_a s_a."""
    d = design_controller(paper_params.vehicle, paper_params.controller)
    rng = np.random.default_rng(3)
    for _ in range(5):
        x_a = rng.normal(size=12)
        y_c = rng.normal(size=4)
        v = d.L_a @ x_a + d.L_c @ y_c
        s_dot = d.S_a @ (d.system.A_a @ x_a + d.system.B_a @ v + d.system.B_c @ y_c)
        assert_allclose(s_dot, d.Phi_a @ (d.S_a @ x_a), atol=1e-10)
    assert_allclose(d.S_a @ d.system.B_a, np.eye(4), atol=1e-12)
    # the reduced-order motion A11 - A12 M_a is stable
    assert np.all(d.poles.real < 0)


def test_octo_design_json():
    out = subprocess.run([sys.executable, "-m", "autopilot.cli.design", "--json"],
                         capture_output=True, text=True, check=True)
    report = json.loads(out.stdout)
    poles = [complex(re, im) for re, im in report["poles"]]
    assert_allclose(poles, PAPER_POLES, atol=1e-4)
    assert abs(report["hover_speed_rad_s"] - 225.5628) < 1e-4
    assert np.array(report["M_a"]).shape == (4, 8)
    assert np.array(report["L_a"]).shape == (4, 12)

"""The batch's sine and cosine (octo_common.batch_trig) against the C library's."""

from __future__ import annotations

import math

import numpy as np
from numpy.testing import assert_allclose, assert_array_equal

from octo_common.batch_trig import PairedTrig, sincos


def test_sincos_agrees_with_the_c_library_to_an_ulp_or_two():
    rng = np.random.default_rng(0)
    angles = np.concatenate([rng.uniform(-0.01, 0.01, 20000), rng.uniform(-4.0, 4.0, 20000),
                             rng.uniform(-2000.0, 2000.0, 20000),
                             [0.0, -0.0, math.pi, -math.pi, 0.5 * math.pi, -0.5 * math.pi,
                              2.0 * math.pi, 1e-300, 5e-324]])
    s, c = sincos(angles)
    assert_allclose(s, [math.sin(a) for a in angles], rtol=0, atol=4.5e-16)
    assert_allclose(c, [math.cos(a) for a in angles], rtol=0, atol=4.5e-16)
    assert np.all(np.isfinite(s)) and np.all(np.isfinite(c))


def test_an_angle_gets_the_same_bits_alone_and_in_arrays_of_any_length():
    """A flight's numbers must not depend on the other flights of its batch."""
    angles = np.random.default_rng(1).uniform(-3.5, 3.5, 1031)
    s_all, c_all = sincos(angles)
    for n in (1, 2, 3, 7, 8, 9, 17, 64, 100):
        for start in (0, 1, 5, 13):
            s, c = sincos(angles[start:start + n])
            assert_array_equal(s, s_all[start:start + n])
            assert_array_equal(c, c_all[start:start + n])
    s, c = sincos(angles[::3])                  # not contiguous
    assert_array_equal(s, s_all[::3])
    assert_array_equal(c, c_all[::3])


def test_paired_trig_keeps_the_cosine_of_the_angle_whose_sine_it_gave():
    trig = PairedTrig()
    a, b = np.array([0.1, 2.0, -3.0]), np.array([0.7, -0.2, 1.5])
    s_a = trig.sin(a)
    assert_array_equal(s_a, sincos(a)[0])
    assert_array_equal(trig.cos(b), sincos(b)[1])     # another angle: computed
    assert_array_equal(trig.cos(a), sincos(a)[1])     # the kept one
    assert_array_equal(trig.cos(a), sincos(a)[1])     # and again, computed


def test_near_zero_the_cosine_is_the_c_librarys_bit_for_bit():
    """Where a vehicle rests on the ground (angles of 1e-12 to 1e-3 rad) the plant's
    ground test weighs thrust * cos(phi) * cos(theta) against the weight: the batch must
    take the same branch as the scalar plant."""
    rng = np.random.default_rng(2)
    angles = rng.uniform(1e-12, 1e-3, 50000) * rng.choice([-1.0, 1.0], 50000)
    assert_array_equal(sincos(angles)[1], [math.cos(a) for a in angles])

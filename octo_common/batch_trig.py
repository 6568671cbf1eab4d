"""Sine and cosine of a batch of angles, from one tangent of the half angle.

On this project's machines numpy evaluates ``sin`` and ``cos`` of float64 arrays one
element at a time through the C library (about 19 us for 1,500 angles), while its ``tan``
runs in SIMD (about 5 us).  With ``t = tan(x / 2)``::

    sin x = 2 t / (1 + t^2),   cos x = (1 - t^2) / (1 + t^2) = 1 - t^2 (2 / (1 + t^2))

which holds for every finite ``x`` (at ``x = pi`` the tangent is about 1.6e16 in
floating point, and the formulas still give 1.2e-16 and -1) and agrees with the C
library to an ulp or two (``tests/test_batch_trig.py``).  The cosine is written as one
minus a small term so that near zero, where a vehicle resting on the ground has its
angles and the plant's ground test compares a thrust with the weight, it is the
correctly rounded value the C library gives (tested bit for bit below 1e-3 rad).  A
flight's result does not depend on the other flights of its array: numpy's ``tan`` gives
an element the same value alone and in an array of any length (tested).

:class:`PairedTrig` serves code written for scalar ``sin`` and ``cos`` functions, such as
:func:`sim_bridge.plant.rk4_substep`, which asks for ``sin(a)`` and then ``cos(a)`` of
the same angle: its ``sin`` computes both and keeps the cosine for the ``cos`` that
follows.

Owns: ``sincos`` of arrays.
Must not: know what the angles are.
"""

from __future__ import annotations

import numpy as np


def sincos(angle: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(sin(angle), cos(angle))`` of an array, through ``tan(angle / 2)``."""
    t = np.tan(0.5 * angle)
    t2 = t * t
    u = 2.0 / (1.0 + t2)
    return t * u, 1.0 - t2 * u


class PairedTrig:
    """``sin`` and ``cos`` functions of arrays for code that asks for both of one angle,
    the sine first: ``sin(a)`` computes both (:func:`sincos`), ``cos(a)`` of that same
    array object returns the kept cosine, of any other computes it."""

    def __init__(self):
        self._angle = None
        self._cos = None

    def sin(self, angle: np.ndarray) -> np.ndarray:
        s, self._cos = sincos(angle)
        self._angle = angle
        return s

    def cos(self, angle: np.ndarray) -> np.ndarray:
        if angle is self._angle:
            self._angle = None
            return self._cos
        return sincos(angle)[1]

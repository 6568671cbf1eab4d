"""Barometer fusion: the barometric height, ``-z + offset``, with the barometer's offset
an error state of its own (EKF2 estimates it apart, in its height-sensor bias
estimator), behind an N-sigma gate (``baro_gate``).

The height is taken above the local origin once it is known (AMSL until a GPS gives
the origin, when none was given); the last height also gives the filter its initial
height and the offset when GPS aiding starts.

Owns: the last height and the barometer's latest innovation and test ratio.
Must not: decide when a fusion may run (:mod:`.ekf`), or touch the state but through
:class:`.error_state.ErrorState`.
"""

from __future__ import annotations

from autopilot.estimation.error_state import BB, POS, ErrorState
from autopilot.estimation.params import EkfParams


class BaroFusion:
    def __init__(self, params: EkfParams):
        self.params = params
        self.last_height: float | None = None
        self.innovation = 0.0
        self.test_ratio = 0.0
        self.rejected = 0
        self.fused = 0

    def height(self, pressure_alt: float, origin_alt_m: float) -> float:
        """The height above the origin of a sample, kept as the last height."""
        self.last_height = pressure_alt - origin_alt_m
        return self.last_height

    def origin_moved(self, origin_alt_m: float) -> None:
        """A GPS gave the origin: the last height, taken AMSL, is now above it."""
        if self.last_height is not None:
            self.last_height -= origin_alt_m

    def fuse(self, state: ErrorState, height: float) -> None:
        innovation = height - (-state.pos[2] + state.baro_offset)
        h = {POS + 2: -1.0, BB: 1.0}
        ratio = state.fuse_gated(h, innovation, self.params.baro_noise_m ** 2,
                                 self.params.baro_gate)
        self.innovation = innovation
        self.test_ratio = ratio
        if ratio > 1.0:
            self.rejected += 1
        else:
            self.fused += 1

"""Gusts on the p, q and r channels (SPEC §4; paper §4.1).

The paper applies "band limited white noise with a variance of 1e-3" to the
body-rate channels.  SPEC §4 reads it as the Simulink Band-Limited White Noise
block: a noise power ``P`` and a sample time ``Ts``; each held sample is
Gaussian with variance ``P / Ts`` and is held over ``[k Ts, (k+1) Ts)``.  The
disturbance enters the plant as an angular acceleration (rad/s^2).

The sequence is a pure function of ``(seed, k)``: samples are drawn in chunks,
each from its own generator seeded with ``[seed, stream, chunk_index]``, so
the value at ``k`` does not depend on which times were asked for before.

Owns: the seeded gust samples.
Must not: read a clock.
"""

from __future__ import annotations

import math
import operator

import numpy as np

#: Samples per chunk (one generator per chunk).
CHUNK_SIZE = 4096

#: Tag in the seed sequence that keeps the gust stream apart from other
#: streams drawn from the same seed (e.g. rotor-speed measurement noise).
GUST_STREAM = 0x67757374

_ZERO = (0.0, 0.0, 0.0)


class GustGenerator:
    """Seeded band-limited white noise on p, q, r (SPEC §4).

    ``sample(t)`` returns the disturbance ``(gust_p, gust_q, gust_r)`` in rad/s^2
    held over ``[k Ts, (k+1) Ts)`` with ``k = floor(t / Ts + 1e-9)``; each axis is
    independent, Gaussian, zero mean, standard deviation ``sqrt(power / Ts)``.
    With ``enabled=False`` or ``power == 0`` it returns zeros.
    """

    __slots__ = ("_active", "_chunk", "_chunk_index", "enabled", "power", "sample_time_s",
                 "seed", "std")

    def __init__(self, power: float, sample_time_s: float, seed: int, enabled: bool = True):
        power = float(power)
        sample_time_s = float(sample_time_s)
        if not math.isfinite(power) or power < 0.0:
            raise ValueError(f"gust power must be finite and >= 0, got {power}")
        if not math.isfinite(sample_time_s) or sample_time_s <= 0.0:
            raise ValueError(f"gust sample time must be finite and > 0, got {sample_time_s}")
        if isinstance(seed, bool):
            raise TypeError("gust seed must be an integer, got a boolean")
        seed = operator.index(seed)
        if seed < 0:
            raise ValueError(f"gust seed must be >= 0, got {seed}")
        self.power = power
        self.sample_time_s = sample_time_s
        self.seed = seed
        self.enabled = bool(enabled)
        self.std = math.sqrt(power / sample_time_s)
        self._active = self.enabled and power > 0.0
        self._chunk_index = -1
        self._chunk: list = []

    @property
    def variance(self) -> float:
        """Variance of each held sample, ``power / Ts`` ((rad/s^2)^2)."""
        return self.std * self.std

    def index(self, t: float) -> int:
        """The sample index ``k`` whose hold interval contains time ``t``."""
        return math.floor(t / self.sample_time_s + 1e-9)

    def sample(self, t: float) -> tuple:
        """The disturbance ``(gust_p, gust_q, gust_r)`` (rad/s^2) held at time ``t`` (s)."""
        if not self._active:
            return _ZERO
        k = math.floor(t / self.sample_time_s + 1e-9)
        chunk_index, j = divmod(k, CHUNK_SIZE)
        if chunk_index != self._chunk_index:
            self._load(chunk_index)
        return self._chunk[j]

    def chunk(self, chunk_index: int) -> np.ndarray:
        """Samples ``chunk_index * CHUNK_SIZE`` .. of the sequence, ``(CHUNK_SIZE, 3)``
        (zeros when the gusts are off)."""
        if chunk_index < 0:
            raise ValueError("gusts are defined for t >= 0 only")
        if not self._active:
            return np.zeros((CHUNK_SIZE, 3))
        rng = np.random.default_rng([self.seed, GUST_STREAM, chunk_index])
        return rng.standard_normal((CHUNK_SIZE, 3)) * self.std

    def _load(self, chunk_index: int) -> None:
        self._chunk = [tuple(row) for row in self.chunk(chunk_index).tolist()]
        self._chunk_index = chunk_index

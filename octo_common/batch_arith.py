"""Array arithmetic whose result for one column depends on that column alone.

A batch of flights keeps one flight per column.  numpy's reductions and products do not
promise an order of summation: ``a.sum(axis=0)`` of an ``(8, 1)`` array is summed
pairwise (its axis is contiguous), of an ``(8, N)`` array row after row, and a BLAS
product's order may change with the shape.  A flight's last digits would then depend on
how many flights share its batch.  These helpers add term after term, in the order the
scalar code adds (Python's ``sum`` from the first term), whatever the shape.

Owns: ordered sums and products over the rows of a batch.
Must not: know what the rows are.
"""

from __future__ import annotations

import numpy as np


def sum_rows(a: np.ndarray) -> np.ndarray:
    """``a[0] + a[1] + ...`` (the sum over the first axis, in order) of a 2-D array.

    numpy reduces the first axis of a C-ordered array of two or more columns row after
    row (its iterator keeps the contiguous axis inside), which is this order; one column
    alone would be summed pairwise, so it is added here term by term
    (``tests/test_batch_runner.py`` checks that a flight's numbers are the same alone
    and in batches of 6 and 12)."""
    if a.ndim == 2 and a.shape[1] > 1 and a.flags.c_contiguous:
        return np.add.reduce(a, axis=0)
    out = a[0].copy()
    for row in a[1:]:
        out += row
    return out


class ConstantProduct:
    """``A @ B`` for a constant matrix ``A`` ``(m, k)`` and any ``B`` ``(k, N)``, each entry
    summed term by term in the order of ``k``, the terms of the zeros of ``A`` left out.

    A term left out adds ``0 * B[k]``, which leaves a finite sum as it was (only the sign
    of a zero sum can differ), so the result is the ordered sum over every ``k`` for a
    finite ``B``.  The sliding-mode gain matrix of the paper's decoupled design has 28
    non-zeros in 128: a row of the result is a few products on ``(N,)`` rows instead of
    ``k`` products on ``(m, N)`` blocks."""

    def __init__(self, A: np.ndarray):
        A = np.array(A, dtype=float)
        if A.ndim != 2:
            raise ValueError(f"expected a matrix, got shape {A.shape}")
        self.shape = A.shape
        self._rows = [[(k, float(A[i, k])) for k in range(A.shape[1]) if A[i, k] != 0.0]
                      for i in range(A.shape[0])]

    def __call__(self, B: np.ndarray) -> np.ndarray:
        if B.shape[0] != self.shape[1]:
            raise ValueError(f"cannot multiply {self.shape} by {B.shape}")
        out = np.zeros((self.shape[0],) + B.shape[1:])
        for i, terms in enumerate(self._rows):
            if not terms:
                continue
            (k0, a0), *rest = terms
            acc = out[i]
            np.multiply(a0, B[k0], out=acc)
            for k, a in rest:
                acc += a * B[k]
        return out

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


def columnwise_product(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``A @ B`` (``A`` ``(m, k)``, ``B`` ``(k, N)``) summed term by term in order."""
    out = A[:, 0:1] * B[0]
    for k in range(1, A.shape[1]):
        out += A[:, k:k + 1] * B[k]
    return out

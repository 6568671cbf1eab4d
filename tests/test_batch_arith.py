"""Ordered sums and products of a batch (octo_common.batch_arith): one flight's column
gets the same bits whatever else is in the batch."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_array_equal

from octo_common.batch_arith import ConstantProduct, sum_rows


def ordered_product(A, B):
    """A @ B with each entry summed over k in order, on Python floats."""
    out = np.zeros((A.shape[0], B.shape[1]))
    for i in range(A.shape[0]):
        for j in range(B.shape[1]):
            acc = A[i, 0] * B[0, j]
            for k in range(1, A.shape[1]):
                acc = acc + A[i, k] * B[k, j]
            out[i, j] = acc
    return out


def test_sum_rows_adds_in_order_for_one_column_and_many():
    rng = np.random.default_rng(0)
    a = rng.normal(0.0, 1.0, (8, 40)) * 10.0 ** rng.integers(-8, 8, (8, 40))
    expected = np.array([sum(a[:, j].tolist()) for j in range(a.shape[1])])
    assert_array_equal(sum_rows(a), expected)
    for j in range(5):
        assert_array_equal(sum_rows(a[:, j:j + 1]), expected[j:j + 1])


def test_constant_product_is_the_ordered_product_without_the_zero_terms():
    rng = np.random.default_rng(1)
    A = rng.normal(0.0, 30.0, (8, 16))
    A[rng.random((8, 16)) < 0.75] = 0.0
    A[3] = 0.0                                      # a row of zeros
    A[0, 0] = -0.0
    B = rng.normal(0.0, 1.0, (16, 25)) * 10.0 ** rng.integers(-6, 6, (16, 25))
    product = ConstantProduct(A)
    expected = ordered_product(A, B)
    assert_array_equal(product(B), expected)
    for j in (0, 7, 24):                            # a column alone: the same bits
        assert_array_equal(product(B[:, j:j + 1]), expected[:, j:j + 1])
    with pytest.raises(ValueError, match="multiply"):
        product(B[:15])

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kaihara_kf.rotations import axis_matrix, euler_to_matrix, matrix_to_euler, normalise_order

ORDERS = ["XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX"]
angle = st.floats(-np.pi, np.pi, allow_nan=False)


@settings(max_examples=60, deadline=None)
@given(order=st.sampled_from(ORDERS), a=angle, b=angle, c=angle)
def test_closed_form_equals_product_of_axis_rotations(order, a, b, c):
    expected = axis_matrix(order[2], c) @ axis_matrix(order[1], b) @ axis_matrix(order[0], a)
    np.testing.assert_allclose(euler_to_matrix([a, b, c], order), expected, atol=1e-12)


@settings(max_examples=60, deadline=None)
@given(order=st.sampled_from(ORDERS), to=st.sampled_from(ORDERS), a=angle, b=angle, c=angle)
def test_decomposition_round_trips_to_any_order(order, to, a, b, c):
    R = euler_to_matrix([a, b, c], order)
    np.testing.assert_allclose(euler_to_matrix(matrix_to_euler(R, to), to), R, atol=1e-9)


@pytest.mark.parametrize("order", ORDERS)
def test_gimbal_lock_still_reproduces_matrix(order):
    for middle in (np.pi / 2, -np.pi / 2):
        R = euler_to_matrix([0.3, middle, -0.7], order)
        np.testing.assert_allclose(euler_to_matrix(matrix_to_euler(R, order), order), R, atol=1e-9)


def test_rotation_is_right_handed():
    np.testing.assert_allclose(axis_matrix("z", np.pi / 2) @ [1, 0, 0], [0, 1, 0], atol=1e-15)
    np.testing.assert_allclose(axis_matrix("x", np.pi / 2) @ [0, 1, 0], [0, 0, 1], atol=1e-15)


@pytest.mark.parametrize("bad", ["XX", "XYZW", "", "ABC"])
def test_bad_orders_are_rejected(bad):
    with pytest.raises(ValueError):
        normalise_order(bad)

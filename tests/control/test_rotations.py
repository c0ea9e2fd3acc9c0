"""The rotation helpers the control code and the simulator share (``uamtool.geometry``), against
SciPy's ``Rotation`` as the independent oracle."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from uamtool.geometry import matrix_to_quat, quat_to_matrix, rotation_angle

finite = st.floats(-1e3, 1e3, allow_nan=False, allow_infinity=False)


@settings(max_examples=300, deadline=None)
@given(st.tuples(finite, finite, finite, finite).filter(lambda q: math.hypot(*q) > 1e-6))
def test_quat_to_matrix_is_scipys(q: tuple[float, float, float, float]) -> None:
    """A scalar-first quaternion of any norm gives SciPy's matrix of the normalised (x, y, z, w) one."""
    w, x, y, z = q
    np.testing.assert_allclose(quat_to_matrix(q), Rotation.from_quat([x, y, z, w]).as_matrix(), atol=1e-14)


def test_zero_quaternion_gives_nans() -> None:
    assert np.isnan(quat_to_matrix(np.zeros(4))).all()


@settings(max_examples=300, deadline=None)
@given(st.tuples(finite, finite, finite), st.sampled_from([1e-9, 1e-4, 1.0, 3.0, math.pi - 1e-7]))
def test_rotation_angle_is_scipys_magnitude(axis: tuple[float, float, float], angle: float) -> None:
    """The angle of exp(S(angle * axis/|axis|)) is ``angle``, as SciPy's magnitude, near 0 and pi too."""
    a = np.array(axis)
    if np.linalg.norm(a) < 1e-6:
        a = np.array([1.0, 0.0, 0.0])
    R = Rotation.from_rotvec(angle * a / np.linalg.norm(a)).as_matrix()
    assert math.isclose(rotation_angle(R), Rotation.from_matrix(R).magnitude(), rel_tol=1e-9, abs_tol=1e-15)
    assert math.isclose(rotation_angle(R), angle, rel_tol=1e-7, abs_tol=1e-15)
    assert math.isclose(rotation_angle(quat_to_matrix(matrix_to_quat(R))), angle, rel_tol=1e-7, abs_tol=1e-9)

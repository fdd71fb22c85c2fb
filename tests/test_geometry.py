"""Rigid transforms (Kabsch) and cable labellings: closed forms and round trips."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.spatial.transform import Rotation

from tendonlab.geometry import CableOrder, RigidTransform

ROT = Rotation.from_euler("xyz", [-92.0, 3.0, 118.0], degrees=True).as_matrix()
TRANS = np.array([-46.0, -33.0, 274.0])


def test_kabsch_recovers_a_known_transform():
    p = np.random.default_rng(0).normal(size=(50, 3)) * 20
    T = RigidTransform.fit(p, p @ ROT.T + TRANS)
    assert_allclose(T.rotation, ROT, atol=1e-12)
    assert_allclose(T.translation, TRANS, atol=1e-10)
    assert T.rms(p, p @ ROT.T + TRANS) < 1e-10


def test_kabsch_never_returns_a_reflection():
    p = np.random.default_rng(1).normal(size=(30, 3))
    mirrored = p * np.array([1.0, 1.0, -1.0])  # no proper rotation maps p onto it
    T = RigidTransform.fit(p, mirrored)
    assert np.linalg.det(T.rotation) == pytest.approx(1.0)
    assert_allclose(T.rotation.T @ T.rotation, np.eye(3), atol=1e-12)


def test_apply_inverse_and_matrix_agree():
    T = RigidTransform(ROT, TRANS)
    p = np.random.default_rng(2).normal(size=(7, 3)) * 30
    assert_allclose(T.apply_inverse(T.apply(p)), p, atol=1e-10)
    assert_allclose(T.inverse().apply(T.apply(p)), p, atol=1e-10)
    homogeneous = np.column_stack([p, np.ones(len(p))]) @ T.matrix.T
    assert_allclose(homogeneous[:, :3], T.apply(p), atol=1e-12)


def test_fit_refuses_too_few_points():
    with pytest.raises(ValueError, match=r"N >= 3"):
        RigidTransform.fit(np.zeros((2, 3)), np.zeros((2, 3)))


def test_cable_order_round_trip_and_jacobian():
    order = CableOrder((0, 2, 1))
    d = np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]])
    assert_allclose(order.to_model(d), d[:, [0, 2, 1]])
    assert_allclose(order.to_robot(order.to_model(d)), d)
    # A Jacobian w.r.t. model cables, re-indexed to robot cables, matches the chain rule.
    J_model = np.random.default_rng(3).normal(size=(3, 3))
    J_robot = order.jacobian_to_robot(J_model)
    step = np.array([0.0, 1.0, 0.0])  # robot cable 2 moves: model cable 3 moves
    assert_allclose(J_robot @ step, J_model @ order.to_model(step))
    with pytest.raises(ValueError, match="not an ordering"):
        CableOrder((0, 0, 1))

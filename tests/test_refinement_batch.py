"""The learned model's refinement runs on the whole batch at once: the same commands as one target
at a time, restarts included; the network's blocks and one-pass Jacobians equal the row-by-row ones."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from numpy.testing import assert_allclose

from tendonlab.control.learned import mlp
from tendonlab.control.learned.config import PRESETS, RESTART_MM
from tendonlab.control.learned.controller import SupervisedController
from tendonlab.control.learned.mlp import NumpyMLP
from tendonlab.control.learned.training import train_supervised
from tendonlab.data import Dataset
from tendonlab.kinematics import ConstantCurvature
from tendonlab.kinematics.grid import action_grid

#: Batch against one by one (mm): only the order of floating-point sums differs.
BATCH_TOL_MM = 1e-9


@pytest.fixture(scope="module")
def model():
    actions = action_grid(3, 0.5, 10.0)
    tips = ConstantCurvature().forward(actions) + np.random.default_rng(0).normal(0, 0.05, (len(actions), 3))
    return train_supervised(Dataset(actions, tips, {"frame": "base"}), replace(PRESETS["fast"], seed=0)).model


def _targets(model) -> np.ndarray:
    """On the workspace, and off it by 1-3 mm (where the first refinement misses and restarts)."""
    rng = np.random.default_rng(1)
    on = ConstantCurvature().forward(action_grid(3, 0.5, 10.0)[rng.choice(1000, 70, replace=False)])
    off = on[:30] + rng.normal(0, 2.0, (30, 3))
    return np.vstack([on, off])


def test_batched_refinement_equals_one_by_one_restarts_included(model):
    targets = _targets(model)
    assert len(targets) > 2 * mlp.BLOCK_ROWS  # the network works through several blocks
    batch, tips = model.inverse(targets, with_tips=True)
    one_by_one = np.array([model.inverse(t) for t in targets])
    assert_allclose(batch, one_by_one, rtol=0, atol=BATCH_TOL_MM)
    # Some targets missed by more than the restart threshold: the restarts ran, in the batch
    # after the first pass, for one target alongside it.
    miss = np.linalg.norm(tips - targets, axis=1)
    assert (miss > RESTART_MM).sum() >= 5 and (miss < 0.05).sum() >= 40
    assert_allclose(tips, model.forward(batch), atol=1e-9)  # the refinement's own tips
    # Through the controller (the far-target check uses those tips): the same commands.
    ctrl = SupervisedController(model, max_distance=None)
    assert_allclose(ctrl.predict(targets), one_by_one, rtol=0, atol=BATCH_TOL_MM)
    assert_allclose(ctrl.predict(targets[5]), one_by_one[5], rtol=0, atol=BATCH_TOL_MM)


@pytest.mark.parametrize(("widths", "activation"), [((3, 40, 3), "tanh"), ((3, 40, 3), "silu"), ((3, 20, 16, 3), "tanh"), ((3, 3), "tanh")])
def test_network_blocks_and_one_pass_jacobian_equal_row_by_row(widths, activation):
    rng = np.random.default_rng(2)
    net = NumpyMLP([(rng.normal(size=(o, i)), rng.normal(size=o)) for i, o in zip(widths[:-1], widths[1:])], activation)
    x = rng.normal(size=(3 * mlp.BLOCK_ROWS + 5, 3))
    y, J = net.value_and_jacobian(x)
    rows = [net.value_and_jacobian(x[i : i + 1]) for i in range(len(x))]
    assert_allclose(y, np.vstack([r[0] for r in rows]), rtol=1e-13, atol=1e-12)
    assert_allclose(J, np.vstack([r[1] for r in rows]), rtol=1e-13, atol=1e-12)
    assert_allclose(net(x), y, rtol=0, atol=0) and assert_allclose(net.jacobian(x), J, rtol=0, atol=0)
    h = 1e-6
    fd = np.stack([(net(x + h * e) - net(x - h * e)) / (2 * h) for e in np.eye(3)], axis=2)
    assert_allclose(J, fd, atol=1e-5 * max(1.0, np.abs(fd).max()))

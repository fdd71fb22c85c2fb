"""The learned model's refinement runs on the whole batch at once: the same commands as one target
at a time, restarts included; the network's blocks and one-pass Jacobians equal the row-by-row ones.
Compiled (numba, the ``fast`` extra) and with the one solver in numpy, it gives the same commands,
and the residual memory's compiled lookup the same terms as its k-d tree."""

from __future__ import annotations

import copy
from dataclasses import replace

import numpy as np
import pytest
from numpy.testing import assert_allclose

from tendonlab.control.learned import mlp
from tendonlab.control.learned.config import PRESETS, RESTART_MM
from tendonlab.control.learned.controller import SupervisedController
from tendonlab.control.learned.memory import AUTO_ROWS, ResidualMemory, compiled_available
from tendonlab.control.learned.mlp import NumpyMLP
from tendonlab.control.learned.refine import compiled_applies, refine, refine_numpy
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


#: The ways to run the refinement: the one solver in numpy, and compiled where numba is installed.
WAYS = [False, pytest.param(True, marks=pytest.mark.skipif(not compiled_available(), reason="numba (the fast extra) is not installed"))]


@pytest.mark.parametrize("compiled", WAYS, ids=["numpy", "compiled"])
def test_batched_refinement_equals_one_by_one_restarts_included(model, compiled):
    model = copy.copy(model)
    model.compiled = compiled
    assert compiled_applies(model) is compiled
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


needs_numba = pytest.mark.skipif(not compiled_available(), reason="numba (the fast extra) is not installed")


@needs_numba
def test_compiled_refinement_gives_the_numpy_commands(model):
    """The compiled refinement (one target and the batch) against the one solver in numpy, restarts
    included, to the same 1e-9 mm; and with the starts given instead of the inverse network's."""
    targets = _targets(model)
    fast = copy.copy(model)
    fast.compiled = True
    slow = copy.copy(model)
    slow.compiled = False
    batch, tips = fast.inverse(targets, with_tips=True)
    assert_allclose(batch, slow.inverse(targets), rtol=0, atol=BATCH_TOL_MM)
    assert_allclose(tips, slow.forward(batch), atol=1e-9)
    assert_allclose(np.array([fast.inverse(t) for t in targets[:20]]), batch[:20], rtol=0, atol=BATCH_TOL_MM)
    d = model.inverse_raw(targets)
    for x, r in (refine(fast, targets, 3, d), refine_numpy(slow, targets, d, 3)):
        assert_allclose(x, batch, rtol=0, atol=BATCH_TOL_MM)
        assert_allclose(r, tips - targets, rtol=0, atol=1e-9)


@needs_numba
def test_by_default_one_target_and_small_batches_run_compiled(model):
    """``compiled=None`` (the default): compiled up to AUTO_ROWS targets, the numpy path above, the
    same commands either way (the batch test above compares them at 1e-9 mm)."""
    assert model.compiled is None
    assert compiled_applies(model, 1) and compiled_applies(model, AUTO_ROWS) and not compiled_applies(model, AUTO_ROWS + 1)
    targets = _targets(model)[: AUTO_ROWS + 1]
    assert_allclose(model.inverse(targets[:AUTO_ROWS]), model.inverse(targets)[:AUTO_ROWS], rtol=0, atol=BATCH_TOL_MM)


@needs_numba
def test_compiled_memory_lookup_equals_the_tree_ties_included():
    """On a 0.1 mm grid of commands (the ARM-Lab data's), neighbours often tie for the eighth
    place; those commands go to the tree, the others get the compiled lookup's terms."""
    from tendonlab.control.learned import _kernels

    rng = np.random.default_rng(3)
    actions = action_grid(3, 0.1, 2.0)
    mem = ResidualMemory(actions, rng.normal(0, 0.3, (len(actions), 3)), 0.1, compiled=True)
    queries = np.vstack([actions[::7], actions[::5] + rng.normal(0, 0.04, (len(actions[::5]), 3)), rng.uniform(-0.5, 2.5, (300, 3))])
    out, ambiguous = _kernels.memory_term(queries, *mem._grid_cells(), mem.actions, mem.residuals, mem.scale, mem.radius, 8)
    assert ambiguous[: len(actions[::7])].sum() >= 10 and (~ambiguous).sum() > len(queries) // 2
    tree = mem._tree_term(queries)
    assert_allclose(out[~ambiguous], tree[~ambiguous], rtol=0, atol=1e-14)
    assert_allclose(mem.term(queries), tree, rtol=0, atol=1e-14)
    assert np.abs(tree).sum(axis=1).min() == 0.0 and np.abs(tree).max() > 0.1  # far queries: no neighbour


@needs_numba
def test_rows_whose_memory_lookup_ties_go_to_the_numpy_path(model):
    """Starts on the training grid, a memory radius wider than its spacing: the first lookups tie,
    those rows are refined by the one solver, with the same result as the numpy path throughout."""
    wide = copy.deepcopy(model)
    wide.config = replace(wide.config, memory_scale=0.3)  # radius 0.9 mm on the 0.5 mm grid
    wide.set_memory(*wide.memory)
    fast, slow = copy.copy(wide), copy.copy(wide)
    fast.compiled, slow.compiled = True, False
    starts = wide.memory[0][::40]
    targets = wide.forward(starts) + np.random.default_rng(4).normal(0, 0.3, (len(starts), 3))
    calls = []

    def spy(m, p, d, steps):
        calls.append(len(p))
        return refine_numpy(m, p, d, steps)

    import tendonlab.control.learned.refine as refine_module

    original = refine_module.refine_numpy
    refine_module.refine_numpy = spy
    try:
        x, r = refine(fast, targets, 3, starts)
    finally:
        refine_module.refine_numpy = original
    assert calls and 0 < calls[0] < len(starts)  # some rows, not all, went to the numpy path
    x_slow, r_slow = refine_numpy(slow, targets, starts, 3)
    assert_allclose(x, x_slow, rtol=0, atol=BATCH_TOL_MM)
    assert_allclose(r, r_slow, rtol=0, atol=1e-9)

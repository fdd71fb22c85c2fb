"""Torch in, torch out: the constant-curvature model on tensors (autograd, device, dtype) equals
the numpy path, and both refuse displacements off the rails unless told to extrapolate."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
import torch
from numpy.testing import assert_allclose

from tendonlab.kinematics import ConstantCurvature
from tendonlab.rails import RailError

#: The tensor path equals the numpy path to this (mm, and mm/mm for the Jacobian), in float64.
TOL_MM = 1e-9
DEVICES = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])


def _commands(seed=0, n=64):
    d = np.random.default_rng(seed).uniform(0.0, 10.0, (n, 3))
    d[0] = 0.0  # straight
    d[1] = [1e-7, 0.0, 0.0]  # a bend in the series branch
    d[2] = [4.0, 4.0, 4.0]  # equal pull: straight and compressed
    d[3] = [10.0, 0.0, 0.0]  # on the rail maximum
    d[4] = [0.0, 0.03, 0.0]  # in the series of the Jacobian's slope
    return d


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("name", ["forward", "pose", "jacobian"])
def test_tensors_give_tensors_equal_to_numpy(name, device):
    cc = ConstantCurvature()
    d = _commands()
    want = getattr(cc, name)(d)
    t = torch.tensor(d, dtype=torch.float64, device=device, requires_grad=True)
    got = getattr(cc, name)(t)
    assert isinstance(got, torch.Tensor) and got.device == t.device and got.dtype == torch.float64
    assert got.requires_grad and got.shape == want.shape
    assert_allclose(got.detach().cpu().numpy(), want, rtol=0, atol=TOL_MM)
    one = getattr(cc, name)(t[5])  # a single command: no batch axis, as with numpy
    assert_allclose(one.detach().cpu().numpy(), want[5], rtol=0, atol=TOL_MM)
    # float32 too (bent rows: at a straight pose the bending plane's angle, hence the pose's
    # rotation about z, is set by round-off in any precision)
    as32 = getattr(cc, name)(t.detach()[5:].float())
    assert as32.dtype == torch.float32
    assert_allclose(as32.cpu().numpy(), want[5:], rtol=0, atol=1e-3)


@pytest.mark.parametrize("device", DEVICES)
def test_gradcheck_of_forward_pose_and_jacobian(device):
    cc = ConstantCurvature(n_cables=4, cable_radius=6.0, length=120.0, cable_angle_offset=0.3)
    x = torch.tensor(np.random.default_rng(1).uniform(0.5, 9.5, (5, 4)), dtype=torch.float64, device=device, requires_grad=True)
    assert torch.autograd.gradcheck(cc.forward, (x,))
    assert torch.autograd.gradcheck(cc.pose, (x,))
    assert torch.autograd.gradcheck(cc.jacobian, (x,))
    assert torch.autograd.gradgradcheck(cc.forward, (x,))


def test_autograd_of_forward_is_the_analytic_jacobian_also_at_the_straight_pose():
    cc = ConstantCurvature()
    for d in _commands(seed=2, n=8):
        t = torch.tensor(d, dtype=torch.float64)
        J = torch.autograd.functional.jacobian(cc.forward, t)
        assert torch.isfinite(J).all()
        assert_allclose(J.numpy(), cc.jacobian(d), rtol=0, atol=1e-9)


def test_a_loss_on_tips_trains_displacements():
    """Gradient descent through the tensor path reaches a tip (what a differentiable model is for)."""
    cc = ConstantCurvature()
    target = torch.tensor(cc.forward(np.array([2.0, 5.0, 0.0])))
    d = torch.full((3,), 1.0, dtype=torch.float64, requires_grad=True)
    opt = torch.optim.Adam([d], lr=0.1)
    for _ in range(300):
        opt.zero_grad()
        loss = ((cc.forward(d) - target) ** 2).sum()
        loss.backward()
        opt.step()
        with torch.no_grad():
            d.clamp_(0.0, 10.0)
    assert float(loss.detach()) ** 0.5 < 0.05  # mm


@pytest.mark.parametrize("as_tensor", [False, True])
@pytest.mark.parametrize("name", ["forward", "pose", "jacobian"])
def test_off_the_rails_is_refused_unless_extrapolate(name, as_tensor):
    cc = ConstantCurvature()
    wrap = (lambda a: torch.tensor(a, dtype=torch.float64)) if as_tensor else np.asarray
    method = getattr(cc, name)
    with pytest.raises(RailError, match="cable 2: 12 mm is above the rail maximum 10 mm"):
        method(wrap([0.0, 12.0, 1.0]))
    with pytest.raises(RailError, match="row 1, cable 3: -0.5 mm is below the rail minimum 0 mm"):
        method(wrap([[1.0, 0.0, 0.0], [0.0, 1.0, -0.5]]))
    with pytest.raises(RailError, match="not a finite displacement"):
        method(wrap([np.nan, 0.0, 0.0]))
    beyond = method(wrap([0.0, 12.0, 1.0]), extrapolate=True)  # the formula, evaluated there
    value = beyond.numpy() if as_tensor else beyond
    assert np.isfinite(value).all()
    roundoff = method(wrap([10.0 + 1e-12, 0.0, -1e-12]))  # float round-off is not a command off the rails
    assert_allclose(np.asarray(roundoff), method(np.array([10.0, 0.0, 0.0]), extrapolate=True), atol=1e-9)


def test_kinematics_loads_torch_only_for_a_tensor():
    code = (
        "import sys\n"
        "from tendonlab.kinematics import ConstantCurvature\n"
        "ConstantCurvature().forward([1.0, 0.0, 0.0]); ConstantCurvature().jacobian([1.0, 0.0, 0.0])\n"
        "print('torch' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"

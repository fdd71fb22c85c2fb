"""Kinematic models: constant curvature (n tendons), piecewise constant curvature (m segments),
the Cosserat rod; calibration and learned models build on them."""

from tendonlab._lazy import lazy_names
from tendonlab.kinematics.base import BackboneModel, ForwardMap, InvertibleModel, KinematicModel, WorkspaceError
from tendonlab.kinematics.constant_curvature import ArcParameters, ConstantCurvature
from tendonlab.kinematics.cosserat_segment import RodSegment
from tendonlab.kinematics.pcc import PiecewiseConstantCurvature

#: Public names that need torch (the Cosserat rod's batched solver), loaded on first use.
_LAZY = {
    "CosseratRod": "tendonlab.kinematics.cosserat",
}

__all__ = [
    "ArcParameters",
    "BackboneModel",
    "ConstantCurvature",
    "CosseratRod",
    "ForwardMap",
    "InvertibleModel",
    "KinematicModel",
    "PiecewiseConstantCurvature",
    "RodSegment",
    "WorkspaceError",
]

__getattr__, __dir__ = lazy_names(__name__, globals(), _LAZY)

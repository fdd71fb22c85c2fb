"""Kinematic models: constant curvature (n tendons), piecewise constant curvature (m segments);
calibration and learned models build on them."""

from tendonlab.kinematics.base import BackboneModel, ForwardMap, InvertibleModel, KinematicModel, WorkspaceError
from tendonlab.kinematics.constant_curvature import ArcParameters, ConstantCurvature
from tendonlab.kinematics.pcc import PiecewiseConstantCurvature

__all__ = [
    "ArcParameters",
    "BackboneModel",
    "ConstantCurvature",
    "ForwardMap",
    "InvertibleModel",
    "KinematicModel",
    "PiecewiseConstantCurvature",
    "WorkspaceError",
]

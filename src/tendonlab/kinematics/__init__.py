"""Kinematic models: constant curvature (n tendons); calibration and learned models build on it."""

from tendonlab.kinematics.base import BackboneModel, ForwardMap, InvertibleModel, KinematicModel, WorkspaceError
from tendonlab.kinematics.constant_curvature import ArcParameters, ConstantCurvature

__all__ = [
    "ArcParameters",
    "BackboneModel",
    "ConstantCurvature",
    "ForwardMap",
    "InvertibleModel",
    "KinematicModel",
    "WorkspaceError",
]

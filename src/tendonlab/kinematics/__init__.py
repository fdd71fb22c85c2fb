"""Kinematic models: constant curvature (n tendons); calibration and learned models build on it."""

from tendonlab.kinematics.base import KinematicModel, WorkspaceError
from tendonlab.kinematics.constant_curvature import ArcParameters, ConstantCurvature

__all__ = ["ArcParameters", "ConstantCurvature", "KinematicModel", "WorkspaceError"]

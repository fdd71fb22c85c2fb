"""One segment of a :class:`~tendonlab.kinematics.cosserat.CosseratRod`: its length, stiffness,
self-weight, and the tendons that end at its end."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tendonlab.kinematics.constant_curvature import cable_layout

__all__ = ["RodSegment"]


@dataclass(frozen=True)
class RodSegment:
    """One segment of the rod and the tendons that end at its end.

    ``length`` mm; ``bending_stiffness`` EI and ``torsional_stiffness`` GJ (N mm^2);
    ``axial_stiffness`` EA and ``shear_stiffness`` GA (N); ``weight`` N/mm (self-weight per unit
    length, along the rod's ``gravity``); ``n_tendons`` tendons (0: a segment the tendons only pass
    through, e.g. a stiffer part of the body) at ``tendon_radius`` mm (one value or one per
    tendon) and angles ``tendon_angles`` rad (default: equally spaced from
    ``pi/2 + angle_offset``); ``disks``: spacer disks along the segment (disk routing only), the last
    at its end. Defaults: the thesis robot's segment (110 mm, 3 tendons at 5 mm) with the
    stiffness of a solid 12 mm TPU rod (E ~ 30 MPa), no weight.

    Examples
    --------
    >>> segment = RodSegment()
    >>> segment.length, segment.n_tendons, segment.offsets().round(3)
    (110.0, 3, array([[ 0.  ,  5.  ],
           [-4.33, -2.5 ],
           [ 4.33, -2.5 ]]))
    """

    length: float = 110.0
    bending_stiffness: float = 3.0e4
    torsional_stiffness: float = 2.0e4
    axial_stiffness: float = 3.4e3
    shear_stiffness: float = 1.1e3
    weight: float = 0.0
    n_tendons: int = 3
    tendon_radius: float | tuple = 5.0
    tendon_angles: tuple | None = None
    angle_offset: float = 0.0
    disks: int = 10

    def __post_init__(self) -> None:
        for name in ("length", "bending_stiffness", "torsional_stiffness", "axial_stiffness", "shear_stiffness"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"RodSegment.{name} must be a positive finite number, got {value}")
        if not (np.isfinite(self.weight) and self.weight >= 0):
            raise ValueError(f"RodSegment.weight must be >= 0 N/mm, got {self.weight}")
        if int(self.n_tendons) != self.n_tendons or self.n_tendons < 0:
            raise ValueError(f"RodSegment.n_tendons must be an integer >= 0, got {self.n_tendons}")
        if int(self.disks) != self.disks or self.disks < 1:
            raise ValueError(f"RodSegment.disks must be an integer >= 1, got {self.disks}")
        radii = np.broadcast_to(np.asarray(self.tendon_radius, dtype=float), (self.n_tendons,))
        if not (np.isfinite(radii).all() and (radii > 0).all()):
            raise ValueError(f"RodSegment.tendon_radius must be positive mm, got {self.tendon_radius}")
        if self.tendon_angles is not None and len(self.tendon_angles) != self.n_tendons:
            raise ValueError(f"RodSegment.tendon_angles: {len(self.tendon_angles)} angles for {self.n_tendons} tendons")

    def offsets(self) -> np.ndarray:
        """``(n_tendons, 2)`` mm: the body-frame offsets ``(x, y)`` of its tendons."""
        radii = np.broadcast_to(np.asarray(self.tendon_radius, dtype=float), (self.n_tendons,))
        angles = cable_layout(self.n_tendons, self.angle_offset) if self.tendon_angles is None else np.asarray(self.tendon_angles, float)
        return np.stack([radii * np.cos(angles), radii * np.sin(angles)], axis=1)

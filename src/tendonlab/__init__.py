"""tendonlab: a toolkit for cable-driven continuum robots.

Millimetres for lengths and displacements, radians for angles, seconds for time, at every public
function. Arrays are batch-first: actions ``(N, n_cables)``, points ``(N, 3)``.
"""

from tendonlab._version import __version__

__all__ = ["__version__"]

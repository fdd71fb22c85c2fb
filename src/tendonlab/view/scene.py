"""What the console draws in viser's 3-D scene: backbone, tip, markers, target, trajectory, workspace.

Points are mm in the robot's frame; the scene holds them at :data:`SCALE` scene units per mm
(1 unit = 100 mm), a size the browser's camera and grid handle well. :func:`error_colours` is the
one colour scale for errors (green at 0, yellow at half of ``scale_mm``, red from ``scale_mm``)::

    error_colours(np.array([0.0, 5.0, 20.0]), scale_mm=10.0)   # green, yellow, red rows (uint8)
"""

from __future__ import annotations

import threading

import numpy as np

#: Scene units per mm.
SCALE = 0.01

BACKBONE_COLOUR = (40, 90, 200)
TIP_COLOUR = (220, 40, 40)
MARKER_COLOUR = (250, 150, 20)
TARGET_COLOUR = (20, 170, 60)
TRAJECTORY_COLOUR = (120, 120, 120)
DONE_COLOUR = (20, 170, 60)
WORKSPACE_COLOUR = (150, 170, 210)


def error_colours(errors, scale_mm: float) -> np.ndarray:
    """``(N, 3)`` uint8 RGB for errors ``(N,)`` mm: green at 0 to yellow at ``scale_mm / 2`` to red
    at ``scale_mm`` and beyond; NaN errors are grey.

    Examples
    --------
    >>> error_colours(np.array([0.0, 10.0]), 10.0).tolist()
    [[30, 170, 60], [220, 40, 40]]
    """
    e = np.asarray(errors, dtype=float).reshape(-1)
    if not scale_mm > 0:
        raise ValueError(f"error colour scale must be > 0 mm, got {scale_mm}")
    f = np.clip(e / scale_mm, 0.0, 1.0)
    green, yellow, red = np.array([30, 170, 60.0]), np.array([235, 200, 40.0]), np.array([220, 40, 40.0])
    low = f[:, None] < 0.5
    a = np.where(low, f[:, None] * 2, (f[:, None] - 0.5) * 2)
    out = np.where(low, green + a * (yellow - green), yellow + a * (red - yellow))
    out[~np.isfinite(e)] = 150.0
    return np.round(out).astype(np.uint8)


def decimate(points: np.ndarray, limit: int) -> np.ndarray:
    """At most ``limit`` rows of ``points`` ``(N, ...)``, evenly spaced (all of them if fewer).

    Examples
    --------
    >>> decimate(np.arange(10), 3).tolist()
    [0, 4, 9]
    """
    points = np.asarray(points)
    if len(points) <= limit:
        return points
    return points[np.linspace(0, len(points) - 1, limit).round().astype(int)]


class ConsoleScene:
    """The scene nodes of a console or a replay on a viser ``server`` (all inputs mm, robot frame).

    Each ``set_*`` creates its node on first use and updates it after; None hides it. Threads
    may draw at once (a live view, a follow, a script): each change holds the scene's :attr:`lock`.

    Examples
    --------
    On a viser server of one's own (a free port; its banner kept off the output), the backbone
    ``(points, 3)`` mm and the tip ``(3,)`` mm of the straight robot:

    >>> import contextlib, io
    >>> import viser
    >>> from tendonlab.kinematics import ConstantCurvature
    >>> with contextlib.redirect_stdout(io.StringIO()):
    ...     server = viser.ViserServer(port=0, verbose=False)
    >>> scene = ConsoleScene(server)
    >>> scene.set_backbone(ConstantCurvature().backbone(np.zeros((1, 3)), points=10)[0])
    >>> scene.set_tip([0.0, 0.0, 110.0])
    >>> scene.set_target(None)                      # nothing to hide yet
    >>> sorted(scene._nodes)
    ['backbone', 'base', 'tip']
    >>> with contextlib.redirect_stdout(io.StringIO()):
    ...     server.stop()
    """

    def __init__(self, server, *, tip_radius_mm: float = 2.0) -> None:
        self.server = server
        self.scene = server.scene
        self.tip_radius = tip_radius_mm * SCALE
        self._nodes: dict[str, object] = {}
        self._trajectory: np.ndarray | None = None
        self.lock = threading.RLock()
        self.scene.set_up_direction("+z")
        self.scene.configure_default_lights(cast_shadow=False)  # shadows cost the page a render pass per update

    def _hide(self, name: str) -> None:
        node = self._nodes.get(name)
        if node is not None:
            node.visible = False

    def _sphere(self, name: str, point, colour, radius: float) -> None:
        with self.lock:
            if point is None or not np.isfinite(point).all():
                self._hide(name)
                return
            position = np.asarray(point, dtype=float) * SCALE
            node = self._nodes.get(name)
            if node is None:
                self._nodes[name] = self.scene.add_icosphere(f"/{name}", radius=radius, color=colour, position=position, subdivisions=2)
                return
            node.position = position
            node.visible = True

    def _cloud(self, name: str, points, colours, size_mm: float) -> None:
        with self.lock:
            if points is None or len(points) == 0:
                self._hide(name)
                return
            pts = np.asarray(points, dtype=np.float32) * SCALE
            node = self._nodes.get(name)
            if node is None or len(node.points) != len(pts):
                if node is not None:
                    node.remove()
                self._nodes[name] = self.scene.add_point_cloud(f"/{name}", points=pts, colors=colours, point_size=size_mm * SCALE,
                                                               point_shape="circle")
                return
            node.points = pts
            if not isinstance(colours, tuple):
                node.colors = colours
            node.visible = True

    def set_backbone(self, points) -> None:
        """The backbone ``(k, 3)`` mm base to tip (None: hidden)."""
        with self.lock:
            if points is None:
                self._hide("backbone")
                return
            pts = np.asarray(points, dtype=float) * SCALE
            node = self._nodes.get("backbone")
            if node is None:
                self._nodes["backbone"] = self.scene.add_spline_catmull_rom(
                    "/backbone", points=pts, thickness=6.0 * SCALE, color=BACKBONE_COLOUR)
                self._nodes["base"] = self.scene.add_icosphere("/base", radius=4.0 * SCALE, color=(60, 60, 60), position=pts[0])
                return
            node.points = pts
            node.visible = True

    def set_tip(self, tip) -> None:
        """The measured tip ``(3,)`` mm (None or NaN: hidden)."""
        self._sphere("tip", tip, TIP_COLOUR, self.tip_radius)

    def set_markers(self, markers) -> None:
        """The backbone markers ``(k, 3)`` mm; NaN rows (occluded) are left out."""
        if markers is None:
            self._hide("markers")
            return
        m = np.asarray(markers, dtype=float).reshape(-1, 3)
        self._cloud("markers", m[np.isfinite(m).all(axis=1)], MARKER_COLOUR, 3.0)

    def set_target(self, target) -> None:
        """The current target ``(3,)`` mm (None: hidden)."""
        self._sphere("target", target, TARGET_COLOUR, self.tip_radius * 1.2)

    def set_trajectory(self, points) -> None:
        """The trajectory ``(N, 3)`` mm as a line through its targets (None: hidden)."""
        with self.lock:
            if points is None:
                self._hide("trajectory")
                self._hide("done")
                self._trajectory = None
                return
            self._trajectory = np.asarray(points, dtype=float)
            segments = np.stack([self._trajectory[:-1], self._trajectory[1:]], axis=1) * SCALE
            node = self._nodes.pop("trajectory", None)
            if node is not None:
                node.remove()
            self._nodes["trajectory"] = self.scene.add_line_segments("/trajectory", points=segments.astype(np.float32),
                                                                     colors=TRAJECTORY_COLOUR, thickness=1.0 * SCALE)
            self.set_progress(0)

    def set_progress(self, done: int) -> None:
        """Mark the first ``done`` targets of the trajectory as reached."""
        if self._trajectory is None:
            return
        if done:
            self._cloud("done", self._trajectory[:done], DONE_COLOUR, 2.5)
        else:
            self._hide("done")

    def set_trail(self, points, errors, scale_mm: float, *, name: str = "trail", size_mm: float = 2.0) -> None:
        """Points ``(N, 3)`` mm coloured by their errors ``(N,)`` mm (:func:`error_colours`)."""
        if points is None or len(points) == 0:
            self._hide(name)
            return
        self._cloud(name, points, error_colours(errors, scale_mm), size_mm)

    def set_points(self, name: str, points, colours, *, size_mm: float = 1.0) -> None:
        """A point cloud ``name`` of ``points`` ``(N, 3)`` mm with ``colours`` ``(N, 3)`` uint8."""
        self._cloud(name, points, colours, size_mm)

    def recolour(self, name: str, colours) -> None:
        """New ``colours`` ``(N, 3)`` uint8 for the point cloud ``name`` (its points are not sent again)."""
        with self.lock:
            self._nodes[name].colors = np.asarray(colours, dtype=np.uint8)

    def set_workspace(self, points, *, visible: bool = True) -> None:
        """The reachable workspace ``(N, 3)`` mm as a faint point cloud (decimated to 4000 points)."""
        if points is None:
            self._hide("workspace")
            return
        self._cloud("workspace", decimate(points, 4000), WORKSPACE_COLOUR, 0.8)
        self._nodes["workspace"].visible = visible

    def show_workspace(self, visible: bool) -> None:
        """Show or hide the workspace cloud (a no-op before :meth:`set_workspace`)."""
        node = self._nodes.get("workspace")
        if node is not None:
            node.visible = visible

    def frame_camera(self, points) -> None:
        """Aim new viewers' camera at the bounding box of ``points`` ``(N, 3)`` mm."""
        pts = np.asarray(points, dtype=float).reshape(-1, 3) * SCALE
        pts = pts[np.isfinite(pts).all(axis=1)]
        if not len(pts):
            return
        centre = (pts.min(axis=0) + pts.max(axis=0)) / 2
        size = max(float(np.ptp(pts, axis=0).max()), 50 * SCALE)
        self.server.initial_camera.look_at = centre
        self.server.initial_camera.position = centre + np.array([0.9, -1.1, 0.8]) * size


def pick_point(origin, direction, candidates=None, near=None) -> np.ndarray:
    """The point ``(3,)`` mm a click picks along the ray from ``origin`` ``(3,)`` mm in ``direction``
    ``(3,)``: of ``candidates`` ``(N, 3)`` mm (the workspace) the one closest to the ray in front
    of it; without candidates, the point of the ray closest to ``near`` ``(3,)`` mm (the tip).

    Examples
    --------
    >>> pick_point(np.zeros(3), np.array([0.0, 0.0, 1.0]), np.array([[5.0, 0, 50], [1.0, 0, 80]])).tolist()
    [1.0, 0.0, 80.0]
    """
    o = np.asarray(origin, dtype=float).reshape(3)
    u = np.asarray(direction, dtype=float).reshape(3)
    norm = np.linalg.norm(u)
    if not norm > 0 or not np.isfinite(u).all():
        raise ValueError(f"pick: the ray direction {u.tolist()} is not a direction")
    u = u / norm
    if candidates is not None and len(candidates):
        p = np.asarray(candidates, dtype=float)
        along = (p - o) @ u
        off = np.linalg.norm((p - o) - along[:, None] * u, axis=1)
        off[along <= 0] = np.inf
        if np.isfinite(off).any():
            return p[int(np.argmin(off))].copy()
    if near is None or not np.isfinite(near).all():
        return o + 150.0 * u
    return o + max(float((np.asarray(near, dtype=float) - o) @ u), 0.0) * u

"""The live lab console: a robot and its tracker in the browser, with jog, reach, follow and stop.

:class:`Console` serves a viser page (127.0.0.1 by default) that shows the backbone of the current
command (:mod:`tendonlab.view.backbone`), the measured tip and markers live
(:mod:`tendonlab.view.live`), the target, the trajectory and its progress, the workspace and the
error over time, with the panel of :mod:`tendonlab.view.panel`. Every command goes through
:class:`~tendonlab.view.guard.ConsoleRobot`, so through the robot's own ``move`` / ``home`` and
their rails check, as the CLI's do; a refused command moves nothing and its message is shown on
the page. One motion runs at a time; the emergency stop halts it before its next command and
homes. From Python::

    robot = make_robot("sim:structure1", seed=0)
    with Console(robot, controller="cc", port=0) as console:
        print(console.url)
        console.move([2.0, 0.0, 0.0])          # what a slider does
        console.reach_point([10.0, 0.0, 105.0])  # what the Reach button does
        console.show(target=[0.0, 10.0, 105.0])  # draw from one's own loop
"""

from __future__ import annotations

import threading
import time
from collections import deque
from pathlib import Path

import numpy as np
import viser  # noqa: F401 - the view extra: without it this module does not import, and tendonlab.view names the extra

from tendonlab.control.base import Controller
from tendonlab.control.feedback import FeedbackController, jacobian_of
from tendonlab.control.follow import follow
from tendonlab.control.gate import SafetyGate, check_target_frame
from tendonlab.control.spec import make_controller
from tendonlab.frames import frame_of
from tendonlab.kinematics.constant_curvature import ConstantCurvature
from tendonlab.kinematics.reachability import check_targets
from tendonlab.robots.base import Robot
from tendonlab.tracking import make_tracker
from tendonlab.trajectories import Trajectory, load_trajectory
from tendonlab.view.backbone import FittedBackbone, backbone_model, backbone_points, workspace_points
from tendonlab.view.guard import ConsoleRobot, MotionGate, Stopped
from tendonlab.view.live import LiveSource
from tendonlab.view.motion import MotionSlot, fmt_mm
from tendonlab.view.panel import Panel
from tendonlab.view.safety import Refused, read_only_reason, remote_policy
from tendonlab.view.scene import ConsoleScene
from tendonlab.view.serving import guarded_server, page_url


class Console:
    """A live console for ``robot`` (any :class:`~tendonlab.robots.Robot`, connected by the caller).

    ``tracker``: what the live view reads, a Tracker or a tracker SPEC (default the robot's own
    tracker, else the robot's ``measure``). ``controller``: a Controller or a controller SPEC for Reach and Follow;
    ``feedback``: corrective moves per target (K). ``trajectory``: a Trajectory, ``(N, 3)`` mm or a
    trajectory CSV. ``calibration``: a calibration JSON to draw a measured robot's backbone.
    ``host``/``port``: where the page is served (port 0: a free one); a non-loopback host is
    read-only unless ``allow_remote_control`` (``read_only`` overrides). ``rate``: live updates
    per second; ``live=False`` reads nothing by itself (draw with :meth:`show`). ``log``: a
    callable given one line per command and refusal.

    Examples
    --------
    Headless on a free port (viser's own start and stop lines kept off the output): a
    slider's move, the Reach button, then a target drawn from one's own loop (mm):

    >>> import contextlib, io
    >>> from tendonlab.robots import make_robot
    >>> with contextlib.redirect_stdout(io.StringIO()):
    ...     console = Console(make_robot("sim:structure1", seed=0), controller="cc", port=0, live=False)
    >>> console.move([2.0, 0.0, 0.0]); console.reach_point([10.0, 0.0, 105.0])
    >>> console.message
    'reached [10.000, 0.000, 105.000] mm: measured error ... mm after 1 move(s)'
    >>> console.show(target=[0.0, 10.0, 105.0]); console.url.startswith("http://127.0.0.1:")
    True
    >>> with contextlib.redirect_stdout(io.StringIO()):
    ...     console.close()
    """

    def __init__(self, robot: Robot, *, tracker=None, controller: Controller | str | None = None, feedback: int = 0,
                 trajectory=None, calibration=None, host: str = "127.0.0.1", port: int = 8080,
                 allow_remote_control: bool = False, read_only: bool | None = None, rate: float = 40.0,
                 live: bool = True, log=None) -> None:
        if not rate > 0:
            raise ValueError(f"console rate must be > 0 updates per second, got {rate}")
        if int(feedback) != feedback or feedback < 0:
            raise ValueError(f"feedback must be a whole number of corrective moves >= 0, got {feedback}")
        self.inner = robot
        self.lock, sensor_lock = threading.RLock(), threading.RLock()  # the robot's; its tracker's
        self.gate = MotionGate()
        self.robot = ConsoleRobot(robot, self.lock, self.gate, on_command=self._sent, on_measure=self._measured, sensor_lock=sensor_lock)
        if isinstance(controller, str):
            controller = make_controller(controller, robot=robot)
        self.controller = controller
        self.feedback = int(feedback)
        if isinstance(trajectory, (str, Path)):
            trajectory = load_trajectory(trajectory)
        self.trajectory_frame = frame_of(trajectory)  # a trajectory file records its frame
        check_target_frame(self.trajectory_frame, robot)
        self.trajectory = None if trajectory is None else check_targets(
            trajectory.points if isinstance(trajectory, Trajectory) else trajectory, what="trajectory target")
        self.model, self.model_source = backbone_model(robot, controller=controller, calibration=calibration)
        policy_read_only, self.warning = remote_policy(host, allow_remote_control)
        self.read_only = policy_read_only if read_only is None else bool(read_only)
        self.log = log
        self._own_tracker = make_tracker(tracker) if isinstance(tracker, str) else None  # a SPEC: the console connects it
        if self._own_tracker is not None:
            self._own_tracker.connect()
        self.live = LiveSource(robot, self.lock, self._own_tracker or tracker, sensor_lock)
        # Shared state (every viewer sees the same).
        self.command = np.asarray(robot.position, dtype=float)
        self.tip: np.ndarray | None = None
        self.markers: np.ndarray | None = None
        self.target: np.ndarray | None = None
        self.frame = 0
        self.holder: int | None = None
        self.progress = (0, 0 if self.trajectory is None else len(self.trajectory))
        self.follow_result = None
        self.message = ""
        self.refused = 0  # commands of viewers refused
        self.commands: deque[dict] = deque(maxlen=10000)
        self.history: deque[tuple[float, float]] = deque(maxlen=600)
        self._draws: deque[float] = deque(maxlen=512)
        self.workspace: np.ndarray | None = None
        self.slot = MotionSlot(self.gate)
        self._actor = "python"
        self._started = time.monotonic()
        self._dirty = True
        self._closing = threading.Event()
        self.server, self._secret = guarded_server(host, port, f"tendonlab console: {robot.name}")  # secret URL, same origin
        self.scene = ConsoleScene(self.server)
        self.panel = Panel(self)
        self.scene.set_trajectory(self.trajectory)
        self._draw(force=True)
        self.scene.frame_camera(self._extent())
        threading.Thread(target=self._load_workspace, name="console-workspace", daemon=True).start()
        self.rate = float(rate)
        self._thread = threading.Thread(target=self._loop, name="console-live", daemon=True) if live else None
        if self._thread is not None:
            self._thread.start()

    # ------------------------------------------------------------------------ lifecycle
    @property
    def url(self) -> str:
        """The page's address, ``http://HOST:PORT/SECRET/`` (the secret changes at every start)."""
        return page_url(self.server, self._secret)

    @property
    def busy(self) -> str:
        """What motion is running (``"jog"``, ``"home"``, ``"reach"``, ``"follow"``, ...), or ``""``."""
        return self.slot.what

    def close(self) -> None:
        """Halt any motion, stop the live view and the server (the robot stays connected)."""
        self._closing.set()
        self.gate.stop()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        with self.scene.lock:  # no thread draws on the stopped server
            self.server.stop()
        if self._own_tracker is not None:
            self._own_tracker.close()

    def __enter__(self) -> "Console":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ------------------------------------------------------------------------- commands
    def move(self, d, *, by: str = "python") -> None:
        """Move to displacements ``d`` ``(n,)`` mm (a slider). A move while another jog runs
        replaces the one still waiting (the newest wins); refused while another motion runs."""
        command = self.inner.rails.check(d, what=f"move on {self.inner.name}")
        self.slot.jog((command, by), self._jog)

    def _jog(self, item) -> None:
        self._actor = item[1]
        self.robot.move(item[0])

    def set_cable(self, cable: int, mm: float, *, by: str = "python") -> None:
        """Move cable ``cable`` (0-based) to ``mm``, the others where they are."""
        d = self.command.copy()
        d[self._cable(cable)] = float(mm)
        self.move(d, by=by)

    def step(self, cable: int, delta_mm: float, *, by: str = "python") -> None:
        """Nudge cable ``cable`` (0-based) by ``delta_mm`` (the panel's Step: +-0.1 mm)."""
        d = self.command.copy()
        d[self._cable(cable)] += float(delta_mm)
        self.move(d, by=by)

    def canonical(self, *, by: str = "python") -> None:
        """The same bend with the smallest displacement at 0 (``d - min(d)``)."""
        self.move(self.command - self.command.min(), by=by)

    def home(self, *, by: str = "python") -> None:
        """Send the robot home."""
        self._motion("home", by, self.robot.home)

    def reach_point(self, target, *, by: str = "python") -> None:
        """Send the tip to ``target`` ``(3,)`` mm (robot frame) with the controller (and feedback)."""
        controller = self._controller()  # the one safety gate below refuses before the motion starts
        point = SafetyGate(controller, self.inner).check_targets(np.reshape(target, (1, 3)), what="reach target")[0]

        def run() -> None:
            self.target = point
            result = follow(controller, self.robot, point[None, :], continuous=True)  # one target, from where the robot is
            self._note(f"reached {fmt_mm(point)} mm: measured error {result.measured_errors[0]:.2f} mm after {int(result.steps[0])} move(s)")

        self._motion("reach", by, run)

    def follow(self, *, by: str = "python") -> threading.Thread:
        """Follow the trajectory with the controller in the background (the one follow loop,
        :func:`~tendonlab.control.follow.follow`); returns its thread."""
        if self.trajectory is None:
            raise Refused("no trajectory to follow: start the console with a trajectory (--trajectory FILE)")
        controller = self._controller()
        SafetyGate(controller, self.inner).check_targets(self.trajectory, frame=self.trajectory_frame, what="trajectory target")
        self.slot.begin("follow")
        self._actor = by
        self.progress = (0, len(self.trajectory))
        self.target = self.trajectory[0]
        thread = threading.Thread(target=self._follow_run, args=(controller,), name="console-follow", daemon=True)
        thread.start()
        return thread

    def pause(self, *, by: str = "python") -> None:
        """Hold the running motion before its next command."""
        if not self.slot.what:
            raise Refused("nothing is running to pause")
        self.gate.pause()
        self._note(f"paused {self.slot.what} ({by})")

    def resume(self, *, by: str = "python") -> None:
        """Let a paused motion go on."""
        self.gate.resume()
        self._note(f"resumed ({by})")

    def stop(self, *, by: str = "python") -> None:
        """Halt the running motion before its next command (the robot stays where it is)."""
        if not self.slot.what:
            raise Refused("nothing is running to stop")
        self.gate.stop()
        self._note(f"stop: {self.slot.what} halted before its next command ({by})")

    def emergency_stop(self, *, by: str = "python") -> None:
        """Halt any motion before its next command, drop a waiting jog, home, and take control from
        every viewer. A command already sent to a bench finishes first (its own stop cuts the motors)."""
        self.slot.emergency_stop(lambda: (setattr(self, "_actor", by), self.robot.home()))
        self.holder = None  # nobody commands until a viewer takes control again
        self.panel.show_holder()
        self._note(f"EMERGENCY STOP by {by}: motion halted, robot homed; press Take control to command again")

    def fit_frame(self, *, by: str = "python") -> None:
        """Probe the robot (13 moves, homing before each) and fit the nominal model's frame, to
        draw the backbone of a measured robot that has no calibration."""
        from tendonlab.control.rl.frames import probe_frame  # lazy: gymnasium (the rl package registers its environments)

        nominal = ConstantCurvature(max_displacement=self.inner.rails.max_displacement)

        def run() -> None:
            fit = probe_frame(self.robot, nominal)
            self.model = FittedBackbone(nominal, fit.rotation, fit.translation, fit.cable_order, fit.rms_mm)
            self.model_source = f"a frame fit ({fit.rms_mm:.2f} mm rms over {fit.probes} probes)"
            self._dirty = True
            self._note(f"frame fitted: {fit.rms_mm:.2f} mm rms")

        self._motion("frame fit", by, run)

    def take_control(self, client_id: int) -> None:
        """Give control to viewer ``client_id``; every other viewer watches."""
        if self.read_only:
            raise Refused(read_only_reason(self.server.get_host()))
        self.holder = client_id
        self._note(f"viewer {client_id} holds control")
        self.panel.show_holder()

    # ------------------------------------------------------------------------ drawing
    def show(self, *, tip=None, target=None, markers=None, command=None, trajectory=None, progress: int | None = None) -> None:
        """Draw from one's own loop: a measured ``tip`` ``(3,)`` mm, a ``target``, ``markers``
        ``(k, 3)``, the backbone of ``command`` ``(n,)`` mm, a ``trajectory`` ``(N, 3)`` and how
        many of its targets are done (``progress``). Arguments left None keep what is shown."""
        if tip is not None:
            self._measured(np.asarray(tip, dtype=float).reshape(3))
        if target is not None:
            self.target = check_targets(np.asarray(target, dtype=float).reshape(1, 3), what="target")[0]
        if markers is not None:
            self.markers = np.asarray(markers, dtype=float).reshape(-1, 3)
        if command is not None:
            self.command = self.inner.rails.check(command, what="shown command").copy()
            self._dirty = True
        if trajectory is not None:
            self.trajectory = check_targets(trajectory, what="trajectory target")
            self.scene.set_trajectory(self.trajectory)
            self.progress = (0, len(self.trajectory))
        if progress is not None:
            self.progress = (int(progress), self.progress[1])
        self._draw(force=True)

    def update_rate_hz(self) -> float:
        """Live updates sent to the page per second, over the last second."""
        now = time.monotonic()
        return float(sum(1 for t in self._draws if now - t <= 1.0))

    def error(self) -> float | None:
        """The live error (mm): tip to target, or tip to the model's tip when there is no target."""
        if self.tip is None:
            return None
        ref = self.target
        if ref is None and self.model is not None:
            ref = np.asarray(self.model.forward(self.command), dtype=float).reshape(3)
        return None if ref is None else float(np.linalg.norm(self.tip - ref))

    # ------------------------------------------------------------------------ internals
    def _cable(self, cable: int) -> int:
        if int(cable) != cable or not 0 <= cable < self.inner.n_cables:
            raise Refused(f"cable {cable + 1 if isinstance(cable, int) else cable}: {self.inner.name} has cables 1..{self.inner.n_cables}")
        return int(cable)

    def _controller(self) -> Controller:
        if self.controller is None:
            raise Refused("no controller: start the console with one (--controller SPEC, e.g. cc)")
        if not self.feedback:
            return self.controller
        return FeedbackController(self.controller, jacobian_of(self.controller), self.feedback)

    def _motion(self, what: str, by: str, run) -> None:
        def go() -> None:
            self._actor = by
            run()

        self.slot.run(what, go)

    def _follow_run(self, controller: Controller) -> None:
        try:
            self.follow_result = follow(controller, self.robot, self.trajectory, on_target=self._on_target)
            e = self.follow_result.measured_errors
            self._note(f"follow done: {len(e)} targets, measured error mean {e.mean():.2f} mm, max {e.max():.2f} mm")
        except Stopped:
            self._note(f"follow halted after {self.progress[0]} of {self.progress[1]} targets")
        except Exception as exc:  # shown on the page: the loop's own message names the problem
            self._note(f"follow ended: {exc}")
        finally:
            self.target = None
            self.slot.end()

    def _on_target(self, i: int, reach) -> None:
        self.progress = (i + 1, len(self.trajectory))

    def _sent(self, kind: str, command: np.ndarray) -> None:
        self.command = np.asarray(command, dtype=float).copy()
        if self.slot.what == "follow" and kind == "home" and self.progress[0] < self.progress[1]:
            self.target = self.trajectory[self.progress[0]]
        self.commands.append({"time": time.time(), "kind": kind, "command": self.command.tolist(), "by": self._actor})
        self._say(f"{kind} {fmt_mm(self.command)} mm by {self._actor}")
        self._dirty = True
        with self.scene.lock:
            if not self._closing.is_set():
                self.panel.show_command()

    def _measured(self, tip: np.ndarray) -> None:
        self.tip = np.asarray(tip, dtype=float)

    def _note(self, text: str) -> None:
        self.message = text
        self._say(text)
        with self.scene.lock:
            if not self._closing.is_set():
                self.panel.show_message()

    def _say(self, text: str) -> None:
        if self.log is not None:
            self.log(f"console: {text}")

    def _extent(self) -> np.ndarray:
        pts = [p for p in (backbone_points(self.model, np.zeros(self.inner.n_cables)), self.trajectory) if p is not None]
        return np.vstack(pts) if pts else np.zeros((1, 3))

    def _load_workspace(self) -> None:
        self.workspace = workspace_points(self.inner, self.model)
        with self.scene.lock:
            if self.workspace is not None and not self._closing.is_set():
                self.scene.set_workspace(self.workspace, visible=self.panel.workspace_visible())

    def _loop(self) -> None:
        period = 1.0 / self.rate
        next_tick = time.monotonic()
        while not self._closing.wait(max(0.0, next_tick - time.monotonic())):
            next_tick = max(next_tick + period, time.monotonic() - period)
            sample = self.live.read()
            if sample is not None:
                self.tip = sample.tip
                self.markers = sample.markers
                self.frame = sample.frame
            self._draw(force=sample is not None)

    def _draw(self, *, force: bool = False) -> None:
        now = time.monotonic()
        with self.scene.lock, self.server.atomic():
            if self._closing.is_set():
                return
            if self._dirty:
                self._dirty = False
                self.scene.set_backbone(backbone_points(self.model, self.command))
            if force:
                self._draws.append(now)
                self.scene.set_tip(self.tip)
                self.scene.set_markers(self.markers)
                self.scene.set_target(self.target)
                self.scene.set_progress(self.progress[0])
                error = self.error()
                if error is not None:
                    self.history.append((now - self._started, error))
                self.panel.show_live(error)
            self.panel.tick(now)


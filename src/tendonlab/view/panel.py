"""The console's GUI panel: control, emergency stop, cables, reach, follow, readouts and status.

Every input's callback goes through :meth:`Panel.act`: a viewer that does not hold control (or a
read-only page) is refused before anything is sent, and every refusal (the console's, the rails',
the controller's, the robot's) is shown on the page and told to the viewer who acted. The
emergency stop works for every viewer of a page that may command. Values the server sets itself
(the sliders following the command sent) call the callbacks without a viewer; those are ignored::

    panel = Panel(console)           # built by the Console on its server
    panel.act(client_id, lambda by: console.home(by=by))
"""

from __future__ import annotations

import html

import numpy as np

from tendonlab.view.live import robot_status, status_markdown
from tendonlab.view.safety import Refused, read_only_reason
from tendonlab.view.scene import SCALE, pick_point

#: Errors a command may end in; each is shown on the page (all name the thing and the limit).
COMMAND_ERRORS = (ValueError, RuntimeError)
#: The most corrective moves per target the page accepts (the field's own maximum, checked here too).
MAX_FEEDBACK = 50


class Panel:
    """The GUI of ``console`` (a :class:`~tendonlab.view.console.Console`) on its viser server.

    Examples
    --------
    What a viewer's click does (the console builds its panel; its banner kept off the output):
    refused until the viewer holds control, then sent through the robot's rails check:

    >>> import contextlib, io
    >>> from tendonlab.robots import make_robot
    >>> from tendonlab.view.console import Console
    >>> robot = make_robot("sim:structure1", seed=0)
    >>> with contextlib.redirect_stdout(io.StringIO()):
    ...     console = Console(robot, port=0, live=False)
    >>> panel = console.panel
    >>> panel.act(1, lambda by: console.move([2.0, 0.0, 0.0], by=by)), console.message
    (False, 'refused (viewer 1): viewer 1 does not hold control (nobody does): press Take control first')
    >>> console.holder = 1
    >>> panel.act(1, lambda by: console.move([2.0, 0.0, 0.0], by=by)), robot.position.tolist()
    (True, [2.0, 0.0, 0.0])
    >>> panel.act(1, lambda by: console.move([12.0, 0.0, 0.0], by=by)), console.message
    (False, 'refused (viewer 1): move on sim:structure1: cable 1: 12 mm is above the rail maximum 10 mm')
    >>> with contextlib.redirect_stdout(io.StringIO()):
    ...     console.close()
    """

    def __init__(self, console) -> None:
        self.console = c = console
        gui = c.server.gui
        n, rail = c.inner.n_cables, c.inner.rails.max_displacement
        self.viewers: dict[int, object] = {}  # client id -> that viewer's own "who holds control" note
        self.take = gui.add_button("Take control", order=2, hint="command the robot from this page; other viewers watch")
        self.estop = gui.add_button("EMERGENCY STOP", color="red", order=3, hint="halt any motion before its next command, then home")
        with gui.add_folder("Cables [mm]", order=10):
            self.sliders = [gui.add_slider(f"cable {i + 1}", min=0.0, max=float(rail), step=0.01, initial_value=float(c.command[i]))
                            for i in range(n)]
            self.steps = [gui.add_button_group(f"step {i + 1}", options=("-0.1", "+0.1")) for i in range(n)]
            self.canonical = gui.add_button("Canonical", hint="the same bend with the smallest cable at 0 mm")
            self.home = gui.add_button("Home")
        with gui.add_folder("Reach", order=20):
            self.target = gui.add_vector3("target [mm]", initial_value=(0.0, 0.0, 0.0), step=0.1)
            self.pick = gui.add_checkbox("pick target in scene", initial_value=False)
            self.feedback = gui.add_number("feedback K", initial_value=int(c.feedback), min=0, max=MAX_FEEDBACK, step=1)
            self.reach = gui.add_button("Reach", disabled=c.controller is None)
        with gui.add_folder("Follow", order=30):
            self.progress = gui.add_markdown(self._progress_text())
            self.follow = gui.add_button("Follow", disabled=c.trajectory is None or c.controller is None)
            self.pause = gui.add_button("Pause / resume")
            self.stop = gui.add_button("Stop")
        self.readout = gui.add_html(_readout_html("tip: waiting for the first reading"), order=4)
        self.plot = gui.add_uplot((np.zeros(1), np.zeros(1)), ({"label": "t [s]"}, {"label": "error [mm]", "stroke": "red", "width": 1.5}),
                                  title="error over time [mm]", aspect=2.5, order=5,
                                  scales={"x": {"time": False}})
        self.message = gui.add_markdown("", order=6)
        with gui.add_folder("View", order=50):
            self.workspace = gui.add_checkbox("workspace", initial_value=True)
            self.fit = gui.add_button("Fit frame", hint="probe 13 poses and fit the nominal model's frame (measured robots)")
            self.backbone_note = gui.add_markdown(f"backbone: {c.model_source}")
        with gui.add_folder("Status", order=60):
            self.status = gui.add_markdown("")
        self._wire()
        if c.read_only:
            for handle in self._inputs():
                handle.disabled = True
            for group in self.steps:  # button groups cannot be disabled
                group.visible = False
        self._last = {"plot": 0.0, "status": 0.0}
        self._readout = ""
        c.server.on_client_connect(self._connect)
        c.server.on_client_disconnect(self._disconnect)
        c.server.scene.on_click()(self._click)

    def _inputs(self) -> list:
        return [self.take, self.estop, *self.sliders, self.canonical, self.home, self.target, self.pick,
                self.feedback, self.reach, self.follow, self.pause, self.stop, self.fit]

    # ------------------------------------------------------------------------ callbacks
    def _wire(self) -> None:
        c = self.console
        for i, slider in enumerate(self.sliders):
            self._on(slider, lambda by, i=i, s=slider: c.set_cable(i, s.value, by=by))
        for i, group in enumerate(self.steps):
            self._on(group, lambda by, i=i, g=group: c.step(i, float(g.value), by=by))
        self._on(self.canonical, lambda by: c.canonical(by=by))
        self._on(self.home, lambda by: c.home(by=by))
        self._on(self.reach, lambda by: c.reach_point(np.asarray(self.target.value, dtype=float), by=by))
        self._on(self.feedback, self._set_feedback)
        self._on(self.follow, lambda by: c.follow(by=by))
        self._on(self.pause, lambda by: c.resume(by=by) if c.gate.paused else c.pause(by=by))
        self._on(self.stop, lambda by: c.stop(by=by))
        self._on(self.fit, lambda by: c.fit_frame(by=by))
        self._on(self.estop, lambda by: c.emergency_stop(by=by), control=False)
        self._on(self.take, None, control=False)
        self.workspace.on_update(lambda event: c.scene.show_workspace(self.workspace.value))

    def _on(self, handle, run, *, control: bool = True) -> None:
        register = handle.on_click if hasattr(handle, "on_click") else handle.on_update

        def callback(event) -> None:
            if event.client_id is None:  # the server set the value itself
                return
            if run is None:  # Take control
                self.act(event.client_id, lambda by: self.console.take_control(event.client_id), control=False)
            else:
                self.act(event.client_id, run, control=control)

        register(callback)

    def _set_feedback(self, by: str) -> None:
        value = self.feedback.value
        if not isinstance(value, (int, float)) or value != value or int(value) != value or not 0 <= value <= MAX_FEEDBACK:
            raise Refused(f"feedback K {value}: must be a whole number of corrective moves from 0 to {MAX_FEEDBACK}")
        self.console.feedback = int(value)

    def act(self, client_id: int, run, *, control: bool = True) -> bool:
        """Run ``run(by)`` for viewer ``client_id``; True if it ran. ``control``: only the holder
        may (read-only pages: nobody); any refusal is shown and nothing is sent."""
        c = self.console
        by = f"viewer {client_id}"
        try:
            if c.read_only:
                raise Refused(read_only_reason(c.server.get_host()))
            if control and c.holder != client_id:
                holder = "nobody" if c.holder is None else f"viewer {c.holder}"
                raise Refused(f"{by} does not hold control ({holder} does): press Take control first")
            run(by)
            return True
        except Exception as exc:  # noqa: BLE001 - every failure of an input reaches the page, none only the log
            refused = isinstance(exc, COMMAND_ERRORS)
            said = str(exc) if refused else f"{type(exc).__name__}: {exc} (an error of the console; nothing was sent)"
            c.refused += 1
            c._note(f"refused ({by}): {said}")
            client = c.server.get_clients().get(client_id)
            if client is not None:
                client.add_notification("Refused" if refused else "Error", said, color="red", auto_close_seconds=8.0)
            return False
        finally:
            self.show_command()
            self.feedback.value = int(c.feedback)  # a refused change of K shows the K in use

    def _connect(self, client) -> None:
        c = self.console
        if c.holder is None and not c.read_only:
            c.holder = client.client_id
        self.viewers[client.client_id] = client.gui.add_markdown("", order=1)
        self.show_holder()

    def _disconnect(self, client) -> None:
        self.viewers.pop(client.client_id, None)
        if self.console.holder == client.client_id:
            self.console.holder = None
        self.show_holder()

    def _click(self, event) -> None:
        if not self.pick.value:
            return
        origin = np.asarray(event.ray_origin, dtype=float) / SCALE
        c = self.console

        def run(by: str) -> None:
            point = pick_point(origin, np.asarray(event.ray_direction, dtype=float), c.workspace, c.tip)
            self.target.value = tuple(float(v) for v in point.round(2))
            c.show(target=point)

        self.act(event.client_id, run)

    # ---------------------------------------------------------------------- what is shown
    def workspace_visible(self) -> bool:
        """Whether the workspace toggle is on."""
        return bool(self.workspace.value)

    def show_command(self) -> None:
        """The sliders at the command sent (every viewer's page)."""
        for slider, value in zip(self.sliders, self.console.command):
            slider.value = round(float(value), 4)

    def show_holder(self) -> None:
        """Each viewer's note of who holds control."""
        c = self.console
        for client_id, note in list(self.viewers.items()):
            if c.read_only:
                note.content = f"**Read-only page** (viewer {client_id}): {read_only_reason(c.server.get_host())}"
            elif c.holder == client_id:
                note.content = f"**You hold control** (viewer {client_id})."
            else:
                holder = "nobody" if c.holder is None else f"viewer {c.holder}"
                note.content = f"Watching (viewer {client_id}): {holder} holds control. Press **Take control** to command."

    def show_message(self) -> None:
        """The last note or refusal."""
        self.message.content = self.console.message

    def _progress_text(self) -> str:
        c = self.console
        if c.trajectory is None:
            return "no trajectory (start with --trajectory FILE)"
        done, total = c.progress
        state = c.busy if c.busy == "follow" else "idle"
        if c.gate.paused and c.busy:
            state = "paused"
        return f"{done} of {total} targets reached ({state})"

    def show_live(self, error: float | None) -> None:
        """The readout: measured tip (mm), live error and the reading's frame number."""
        c = self.console
        tip = "tip: occluded" if c.tip is None else "tip [mm]: " + ", ".join(f"{v:.2f}" for v in c.tip)
        if error is None:
            err = ""
        else:
            err = f" · error {error:.2f} mm to {'target' if c.target is not None else 'model'}"
        text = f"{tip}{err} · frame {c.frame}"
        if text != self._readout:
            self._readout = text
            self.readout.content = _readout_html(text)

    def tick(self, now: float) -> None:
        """The slower parts: the error plot (4 Hz), progress and status (1 Hz)."""
        c = self.console
        if now - self._last["plot"] >= 0.25 and len(c.history) >= 2:
            self._last["plot"] = now
            data = np.asarray(c.history, dtype=float)
            self.plot.data = (data[:, 0], data[:, 1])
        if now - self._last["status"] >= 1.0:
            self._last["status"] = now
            self.progress.content = self._progress_text()
            self.backbone_note.content = f"backbone: {c.model_source}"
            robot = robot_status(c.inner, c.lock, query=not c.busy)
            self.status.content = status_markdown(robot, c.live.status()) + f"  \npage updates: {c.update_rate_hz():.0f} per s"


def _readout_html(text: str) -> str:
    """The readout as one paragraph of HTML (cheaper for the page to redraw than Markdown)."""
    return f'<p style="margin: 0.2em 0; padding: 0 0.75em; font-size: 0.9em">{html.escape(text)}</p>'

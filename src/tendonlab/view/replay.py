"""The replay in the browser: a recorded run on a time slider, coloured by error.

:class:`Replay` serves a :class:`~tendonlab.view.recording.Recording` (a dataset, a follow run
folder, a collect journal): every measured tip as a point cloud coloured by its error (green to
red, :func:`~tendonlab.view.scene.error_colours`), the targets of a follow run as a line, and on
the time slider the row's command (its backbone, through the recording's model), its measured
tip and markers (where the data has them), its target and a trail of the rows before it. Play runs the slider: in real time times the
speed where the recording has a ``t`` column, else at :data:`ROWS_PER_SECOND` times the speed.
It moves nothing: there is no robot behind it. The errors need a model (a calibration); they are
found in the background once the first page has opened, so the page opens at once and is coloured
a moment later::

    replay = Replay(load_recording("../shared/data/armlab/measured.csv"), port=0)
    replay.show_row(1000)
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import viser  # noqa: F401 - the view extra: without it this module does not import, and tendonlab.view names the extra

import tendonlab
from tendonlab.kinematics.calibrated import CalibratedModel, CalibrationError
from tendonlab.metrics import error_stats
from tendonlab.view.backbone import backbone_points
from tendonlab.view.recording import Recording
from tendonlab.view.scene import ConsoleScene, decimate, error_colours
from tendonlab.view.serving import guarded_server, page_url

#: Rows per second of a recording without a ``t`` column, at speed 1.
ROWS_PER_SECOND = 10.0
#: Speeds offered by the page.
SPEEDS = ("0.5x", "1x", "2x", "5x", "10x", "100x", "1000x")
#: Rows of the trail behind the current row.
TRAIL = 200
#: Seconds the errors wait for a first page to open before they are computed anyway.
OPEN_FIRST_S = 2.0


class Replay:
    """``recording`` served read-only on ``host``:``port`` (port 0: a free one); ``speed`` the
    starting play speed (one of :data:`SPEEDS` without the ``x``); ``error_scale_mm`` the error
    drawn red (default: the 95th percentile of the errors).

    Examples
    --------
    Three rows of the ``cc`` robot, each tip 1 mm above the model's, their errors found
    before serving (so the page is coloured at once), served on a free port (viser prints the
    page's address on start and a line on close; kept off the output here):

    >>> import contextlib, io
    >>> from tendonlab.kinematics import ConstantCurvature
    >>> from tendonlab.view.recording import Recording
    >>> model = ConstantCurvature()
    >>> commands = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [0.0, 3.0, 0.0]])
    >>> rec = Recording("dataset", "made here", commands, model.forward(commands) + [0.0, 0.0, 1.0], model.rails,
    ...                 metadata={"robot": "cc"})
    >>> rec.reference()[1]
    'the noise-free model of cc'
    >>> with contextlib.redirect_stdout(io.StringIO()):
    ...     replay = Replay(rec, port=0)
    >>> replay.wait_until_coloured(10.0)
    True
    >>> replay.show_row(1)
    >>> print(replay.readout.content)
    row 2 of 3
    command [mm]: 2.00, 0.00, 0.00
    tip [mm]: 0.00, 14.49, 109.04
    error 1.00 mm to the noise-free model of cc
    >>> print(replay.summary.content)
    errors to the noise-free model of cc: mean 1.00, median 1.00, max 1.00 mm; red from 1.00 mm
    >>> with contextlib.redirect_stdout(io.StringIO()):
    ...     replay.close()
    """

    def __init__(self, recording: Recording, *, host: str = "127.0.0.1", port: int = 8080, speed: float = 1.0,
                 error_scale_mm: float | None = None) -> None:
        if f"{speed:g}x" not in SPEEDS:
            raise ValueError(f"replay speed {speed:g}: must be one of {', '.join(s[:-1] for s in SPEEDS)}")
        self.recording = rec = recording
        self.error_scale_mm = error_scale_mm
        self.row = 0
        self.playing = False
        self._clock = (time.monotonic(), 0.0)  # (when, recording time or row there)
        self._closing = threading.Event()
        self.server, self._secret = guarded_server(host, port, f"tendonlab replay: {rec.source}")
        self.scene = ConsoleScene(self.server)
        gui = self.server.gui
        timing = "real time from its t column" if rec.t is not None else f"{ROWS_PER_SECOND:g} rows per second at 1x"
        gui.add_markdown(f"**{rec.kind}** {rec.source}: {len(rec)} rows, {rec.frame} frame; plays at {timing}."
                         + (f"  \n{rec.note}" if rec.note else ""))
        self.slider = gui.add_slider("row", min=0, max=max(len(rec) - 1, 1), step=1, initial_value=0)
        self.play = gui.add_button("Play / pause")
        self.speed = gui.add_dropdown("speed", SPEEDS, initial_value=f"{speed:g}x")
        self.readout = gui.add_markdown("")
        self.summary = gui.add_markdown("errors: measuring against a model ..." if rec.errors is None else "")
        self.plot = None
        self.slider.on_update(lambda event: self.show_row(int(self.slider.value)))
        self.play.on_click(lambda event: self.toggle())
        self.speed.on_update(lambda event: self._restart_clock())
        self.scene.set_trajectory(rec.targets)
        self._cloud()
        self.scene.frame_camera(rec.tips)
        self.show_row(0)
        self._viewer = threading.Event()  # the first page has connected
        self.server.on_client_connect(lambda client: self._viewer.set())
        self._colouring = threading.Thread(target=self._colour, name="replay-errors", daemon=True)
        self._colouring.start()
        self._thread = threading.Thread(target=self._loop, name="replay-play", daemon=True)
        self._thread.start()

    @property
    def url(self) -> str:
        """The page's address, ``http://HOST:PORT/SECRET/`` (the secret changes at every start)."""
        return page_url(self.server, self._secret)

    def wait_until_coloured(self, timeout: float | None = None) -> bool:
        """Wait for the errors (and colours) to be known; True once they are."""
        self._colouring.join(timeout)
        return self.recording.errors is not None

    def close(self) -> None:
        """Stop playing and serving."""
        self._closing.set()
        self._thread.join(timeout=2.0)
        with self.scene.lock:  # no thread draws on the stopped server
            self.server.stop()

    def __enter__(self) -> "Replay":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ------------------------------------------------------------------------- playing
    def toggle(self) -> None:
        """Play from the current row, or pause."""
        self.playing = not self.playing
        self._restart_clock()

    def _factor(self) -> float:
        return float(self.speed.value[:-1])

    def _restart_clock(self) -> None:
        rec = self.recording
        self._clock = (time.monotonic(), float(rec.t[self.row]) if rec.t is not None else float(self.row))

    def _loop(self) -> None:
        while not self._closing.wait(1 / 30):
            if not self.playing:
                continue
            began, at = self._clock
            ahead = at + (time.monotonic() - began) * self._factor() * (1.0 if self.recording.t is not None else ROWS_PER_SECOND)
            if self.recording.t is not None:
                row = int(np.searchsorted(self.recording.t, ahead, side="right")) - 1
            else:
                row = int(ahead)
            row = min(max(row, 0), len(self.recording) - 1)
            if row != self.row:
                self.slider.value = row  # calls show_row
            if row == len(self.recording) - 1:
                self.playing = False  # after the last row is shown: whoever waits for the end sees it

    # ------------------------------------------------------------------------- drawing
    def show_row(self, row: int) -> None:
        """Show row ``row`` (0-based): its command's backbone, tip, target and the trail before it."""
        rec = self.recording
        if not 0 <= row < len(rec):
            raise ValueError(f"replay row {row}: the recording has rows 0..{len(rec) - 1}")
        with self.scene.lock, self.server.atomic():
            if self._closing.is_set():
                return
            self.row = row
            self.scene.set_backbone(backbone_points(rec.model, rec.commands[row]))
            self.scene.set_tip(rec.tips[row])
            self.scene.set_markers(None if rec.markers is None else rec.markers[row])
            self.scene.set_target(None if rec.targets is None else rec.targets[row])
            if rec.targets is not None:
                self.scene.set_progress(row + 1)
            first = max(0, row + 1 - TRAIL)
            if rec.errors is not None:
                self.scene.set_trail(rec.tips[first : row + 1], rec.errors[first : row + 1], self._scale(), size_mm=2.5)
            parts = [f"row {row + 1} of {len(rec)}"]
            if rec.t is not None:
                parts.append(f"t = {rec.t[row]:.3f} s")
            parts.append("command [mm]: " + ", ".join(f"{v:.2f}" for v in rec.commands[row]))
            parts.append("tip [mm]: " + ", ".join(f"{v:.2f}" for v in rec.tips[row]))
            if rec.errors is not None:
                parts.append(f"error {rec.errors[row]:.2f} mm {rec.error_of}")
            self.readout.content = "  \n".join(parts)

    def _scale(self) -> float:
        if self.error_scale_mm is None:
            self.error_scale_mm = max(float(np.percentile(self.recording.errors, 95)), 0.1)
        return self.error_scale_mm

    def _cloud(self) -> None:
        """Every tip, grey until the errors are known; then only the colours are sent."""
        rec = self.recording
        if rec.errors is None:
            self.scene.set_points("all", rec.tips, np.full((len(rec), 3), 170, dtype=np.uint8))
        elif "all" in self.scene._nodes:
            self.scene.recolour("all", error_colours(rec.errors, self._scale()))
        else:
            self.scene.set_points("all", rec.tips, error_colours(rec.errors, self._scale()))

    def _colour(self) -> None:
        rec = self.recording
        try:
            if rec.errors is None:
                # A calibration holds the interpreter for seconds: it runs in another process, once
                # the first page has loaded.
                if self._viewer.wait(OPEN_FIRST_S):
                    self._closing.wait(1.0)
                rec.reference(fit=fit_elsewhere)
        except (ValueError, RuntimeError) as exc:
            with self.scene.lock:
                if not self._closing.is_set():
                    self.summary.content = f"errors: no model to measure them against ({exc})"
            return
        with self.scene.lock:
            if not self._closing.is_set():
                self._show_errors()

    def _show_errors(self) -> None:
        rec = self.recording
        stats = error_stats(rec.errors)
        self.summary.content = (f"errors {rec.error_of}: mean {stats['mean_mm']:.2f}, median {stats['median_mm']:.2f}, "
                                f"max {stats['max_mm']:.2f} mm; red from {self._scale():.2f} mm")
        self._cloud()
        x = rec.t if rec.t is not None else np.arange(len(rec), dtype=float)
        keep = decimate(np.arange(len(rec)), 2000)
        self.plot = self.server.gui.add_uplot(
            (x[keep], rec.errors[keep]),
            ({"label": "t [s]" if rec.t is not None else "row"}, {"label": "error [mm]", "stroke": "red", "width": 1.0}),
            title=f"error {rec.error_of} [mm]", aspect=2.0, scales={"x": {"time": False}})
        self.show_row(self.row)


#: Run by :func:`fit_elsewhere` in a fresh interpreter: rows in (an .npz), the model out (JSON).
_FIT = (
    "import json, sys\n"
    "import numpy as np\n"
    "from tendonlab.view.recording import calibrated_model\n"
    "rows = np.load(sys.argv[1])\n"
    "model = calibrated_model(rows['actions'], rows['tips'], sys.argv[2], float(sys.argv[3]))\n"
    "print(json.dumps(model.to_dict()))\n"
)


def fit_elsewhere(actions, tips, frame: str, max_displacement: float):
    """:func:`~tendonlab.view.recording.calibrated_model` in a fresh Python process (the same
    tendonlab), so that the calibration does not hold this process's interpreter while it serves
    the page; the model comes back as its JSON (:meth:`CalibratedModel.from_dict`).

    Examples
    --------
    Eight tracker-frame rows of the nominal model shifted 5 mm along z, calibrated in another
    process:

    >>> from tendonlab.kinematics import ConstantCurvature
    >>> actions = np.array([[0, 0, 0], [2, 0, 0], [0, 3, 0], [1, 0, 4], [0, 0, 2], [4, 4, 0], [0, 5, 5], [6, 0, 6.0]])
    >>> tips = ConstantCurvature().forward(actions) + [0.0, 0.0, 5.0]
    >>> model = fit_elsewhere(actions, tips, "tracker", 10.0)
    >>> type(model).__name__, model.frame, bool(np.abs(model.forward(actions) - tips).max() < 0.01)
    ('CalibratedModel', 'tracker', True)
    """
    with tempfile.TemporaryDirectory(prefix="tendonlab-replay-") as tmp:
        rows = Path(tmp) / "rows.npz"
        np.savez(rows, actions=np.asarray(actions, dtype=float), tips=np.asarray(tips, dtype=float))
        env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(Path(tendonlab.__file__).resolve().parents[1]),
                                                            os.environ.get("PYTHONPATH", "")])}
        done = subprocess.run([sys.executable, "-c", _FIT, str(rows), frame, repr(float(max_displacement))],
                              capture_output=True, text=True, env=env, timeout=600)
    if done.returncode != 0:
        raise CalibrationError(f"replay: calibrating the reference model failed: {done.stderr.strip().splitlines()[-1:]}")
    return CalibratedModel.from_dict(json.loads(done.stdout), where="the replay's reference model")

"""What a replay shows: the rows of a dataset, a follow run folder or a collect journal.

:func:`load_recording` reads any of the three into one :class:`Recording` (commands, measured
tips, targets where the run had them, a ``t`` column where the data has one) without any slow
work; :meth:`Recording.reference` then finds what the errors are measured against, which may
take a second or two (a calibration), so a replay opens first and colours after:

* a follow run: the measured error to each target (its ``follow.csv``);
* a dataset or a journal: the distance of each measured tip to a model's tip for its command,
  the model being, in order, a calibration JSON given, the noise-free model of the simulated
  robot that made it (``sim:...``, ``cc``), or the constant-curvature model calibrated on a
  seeded sample of at most :data:`CALIBRATION_ROWS` of its rows (tracker-frame data).

::

    rec = load_recording("../shared/data/armlab/measured.csv")
    model, why = rec.reference()          # errors = rec.errors afterwards
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from tendonlab.control.journal import JOURNAL_SUFFIX, journal_header, parse_journal
from tendonlab.data import Dataset, DatasetError
from tendonlab.data.lines import MAX_TEXT_BYTES
from tendonlab.data.tables import read_table
from tendonlab.frames import check_frame_name, check_frames, frame_of
from tendonlab.kinematics.base import BackboneModel
from tendonlab.kinematics.calibrated import load_calibrated_model
from tendonlab.kinematics.calibration import calibrate
from tendonlab.kinematics.grid import action_grid
from tendonlab.rails import Rails
from tendonlab.reading import read_capped
from tendonlab.robots.spec import model_for

#: Rows a replay calibrates its reference model on (seeded sample), to open quickly.
CALIBRATION_ROWS = 2000


@dataclass
class Recording:
    """Rows to replay: ``commands`` ``(N, n)`` mm, ``tips`` ``(N, 3)`` mm, ``targets`` ``(N, 3)``
    mm or None, ``t`` ``(N,)`` s or None (rows are then evenly paced), ``markers`` ``(N, k, 3)`` mm
    (NaN: occluded) or None, ``errors`` ``(N,)`` mm once known (see :meth:`reference`) and
    ``error_of`` what they are measured to; ``kind`` is ``"dataset"``, ``"follow run"`` or
    ``"collect journal"``; ``model`` draws the backbone.

    Examples
    --------
    Three rows made here, each tip 1 mm above the model's; no errors until
    :meth:`reference` finds what they are measured to:

    >>> from tendonlab.kinematics import ConstantCurvature
    >>> model = ConstantCurvature()
    >>> commands = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [0.0, 3.0, 0.0]])
    >>> rec = Recording("dataset", "made here", commands, model.forward(commands) + [0.0, 0.0, 1.0], model.rails,
    ...                 metadata={"robot": "cc"})
    >>> len(rec), rec.errors is None
    (3, True)
    >>> rec.reference()[1], rec.errors.round(3).tolist()
    ('the noise-free model of cc', [1.0, 1.0, 1.0])
    """

    kind: str
    source: str
    commands: np.ndarray
    tips: np.ndarray
    rails: Rails
    frame: str = "base"
    targets: np.ndarray | None = None
    t: np.ndarray | None = None
    markers: np.ndarray | None = None
    errors: np.ndarray | None = None
    error_of: str = ""
    model: BackboneModel | None = None
    metadata: dict = field(default_factory=dict)
    note: str = ""
    calibration: str | None = None

    def __len__(self) -> int:
        return int(len(self.tips))

    def reference(self, *, fit=None) -> tuple[object, str]:
        """Find the model the errors are measured against (module docstring), set :attr:`errors`,
        :attr:`error_of` and :attr:`model` (if it draws a backbone); returns ``(model, why)``.
        A follow run keeps its errors to the targets. ``fit``: what calibrates, called like
        :func:`calibrated_model` (default: it, here; a replay runs it in another process)."""
        model, why = self._reference_model(fit or calibrated_model)
        if isinstance(model, BackboneModel) and self.model is None:
            self.model = model
        if self.errors is None:
            self.errors = np.linalg.norm(np.asarray(model.forward(self.commands), dtype=float) - self.tips, axis=1)
            self.error_of = f"to {why}"
        return model, why

    def _reference_model(self, fit) -> tuple[object, str]:
        if self.calibration is not None:
            return load_calibrated_model(self.calibration), f"the model of calibration {self.calibration}"
        robot = str(self.metadata.get("robot", ""))
        if self.frame == "base" and robot.split(":")[0] in ("sim", "cc"):
            try:
                return model_for(robot), f"the noise-free model of {robot}"
            except (ValueError, RuntimeError):
                pass
        n = len(self)
        rows = np.sort(np.random.default_rng(0).permutation(n)[:CALIBRATION_ROWS]) if n > CALIBRATION_ROWS else np.arange(n)
        model = fit(self.commands[rows], self.tips[rows], self.frame, self.rails.max_displacement)
        return model, f"the constant-curvature model calibrated on {len(rows)} of its rows"


def calibrated_model(actions, tips, frame: str, max_displacement: float):
    """The constant-curvature model calibrated on rows ``actions`` ``(N, n)`` mm, ``tips``
    ``(N, 3)`` mm (in ``frame``, on ``0..max_displacement`` mm rails): a replay's reference.

    Examples
    --------
    Eight tracker-frame rows of the nominal model shifted 5 mm along z: the calibrated model
    finds the shift:

    >>> from tendonlab.kinematics import ConstantCurvature
    >>> actions = np.array([[0, 0, 0], [2, 0, 0], [0, 3, 0], [1, 0, 4], [0, 0, 2], [4, 4, 0], [0, 5, 5], [6, 0, 6.0]])
    >>> tips = ConstantCurvature().forward(actions) + [0.0, 0.0, 5.0]
    >>> model = calibrated_model(actions, tips, "tracker", 10.0)
    >>> model.frame, bool(np.abs(model.forward(actions) - tips).max() < 0.01)
    ('tracker', True)
    """
    return calibrate(Dataset(actions, tips, {"frame": frame, "max_displacement": max_displacement})).model


def load_recording(path, *, calibration=None) -> Recording:
    """A :class:`Recording` of a follow run folder (holding ``follow.csv``), a collect journal
    (``*.partial``) or any dataset file :meth:`Dataset.load` reads. ``calibration``: a calibration
    JSON to measure a dataset's errors against. Raises :class:`DatasetError` naming the path.

    Examples
    --------
    A 3-row dataset of the ``cc`` robot saved here, then read back as a recording:

    >>> from tendonlab.kinematics import ConstantCurvature
    >>> commands = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [0.0, 3.0, 0.0]])
    >>> tips = ConstantCurvature().forward(commands)
    >>> Dataset(commands, tips, {"frame": "base", "max_displacement": 10.0, "robot": "cc"}).save("three.csv")
    >>> rec = load_recording("three.csv")
    >>> rec.kind, len(rec), rec.commands.shape, rec.frame
    ('dataset', 3, (3, 3), 'base')
    >>> load_recording("missing.csv")
    Traceback (most recent call last):
    ...
    tendonlab.errors.DatasetError: missing.csv: no such file or folder to replay
    """
    path = Path(path)
    if path.is_dir():
        rec = _follow_run(path)
    elif not path.exists():
        raise DatasetError(f"{path}: no such file or folder to replay")
    elif path.name.endswith(JOURNAL_SUFFIX):
        rec = _journal(path)
    else:
        rec = _of_dataset("dataset", str(path), Dataset.load(path))
    rec.calibration = None if calibration is None else str(calibration)
    if calibration is not None:
        _apply_calibration(rec, path)
    if rec.t is not None and (rec.t.shape != (len(rec),) or not np.isfinite(rec.t).all() or (np.diff(rec.t) < 0).any()):
        raise DatasetError(f"{path}: its t column must hold {len(rec)} finite, non-decreasing times in s")
    if len(rec) == 0:
        raise DatasetError(f"{path}: no rows to replay")
    return rec


def _follow_run(path: Path) -> Recording:
    table = path / "follow.csv"
    if not table.exists():
        raise DatasetError(f"{path}: a folder to replay must be a follow run (with follow.csv); none found")
    summary = {}
    if (path / "summary.json").exists():
        try:
            summary = json.loads((path / "summary.json").read_text())
        except ValueError as exc:
            raise DatasetError(f"{path / 'summary.json'}: not valid JSON ({exc})") from None
    with open(table) as f:
        header = f.readline().strip().split(",")
    cables = [c for c in header if c.startswith("d") and c[1:].isdigit()]
    if not cables or not {"tx", "ty", "tz", "x", "y", "z", "measured_error_mm"} <= set(header):
        raise DatasetError(f"{table}: header {header} is not the one of a follow run "
                           "(tx,ty,tz,x,y,z,d1..dn,moves,measured_error_mm)")
    values = read_table(table, header)
    col = {name: i for i, name in enumerate(header)}
    commands = values[:, [col[c] for c in cables]]
    limit = max(10.0, float(np.ceil(commands.max(initial=0.0))))
    robot = str(summary.get("robot", ""))
    model = None
    try:
        candidate = model_for(robot) if robot else None
        model = candidate if isinstance(candidate, BackboneModel) else None
    except (ValueError, RuntimeError):
        pass
    # The frame the run measured in (recorded by follow); older runs: the robot's model's.
    recorded = summary.get("frame")
    frame = check_frame_name(recorded, f"{path / 'summary.json'}: field 'frame'") if recorded is not None else None
    frame = frame or (getattr(model, "frame", "base") if model is not None else "base")
    return Recording("follow run", str(path), commands, values[:, [col["x"], col["y"], col["z"]]],
                     model.rails if model is not None else Rails(len(cables), limit), frame,
                     targets=values[:, [col["tx"], col["ty"], col["tz"]]], errors=values[:, col["measured_error_mm"]],
                     error_of="to the target (measured)", model=model, metadata=summary)


def _apply_calibration(rec: Recording, path: Path) -> None:
    """A calibration given for a recording: it must be in the recording's frame (a follow run
    that recorded none takes the calibration's), and it draws the robot when nothing else does."""
    model = load_calibrated_model(rec.calibration)
    frame = frame_of(model, "base")
    if rec.kind == "follow run" and "frame" not in rec.metadata:
        rec.frame = frame
    check_frames(frame, rec.frame, what=f"calibration {rec.calibration} is", against=f"the {rec.kind} {path} is",
                 fix="give the calibration of the robot that recorded it")
    if rec.model is None and isinstance(model, BackboneModel):
        rec.model = model


def _journal(path: Path) -> Recording:
    content = read_capped(path, limit=MAX_TEXT_BYTES, what="collection journal", error=DatasetError)
    try:
        header = journal_header(content)
    except DatasetError as exc:
        raise DatasetError(f"{path}: {exc}") from None
    config, meta = header["config"], dict(header.get("metadata") or {})
    n = int(meta.get("n_cables", 3))
    grid = action_grid(n, float(config["step"]), float(config["max_displacement"]))
    if len(grid) != int(config.get("n_actions", len(grid))):
        raise DatasetError(f"{path}: a journal of {config.get('n_actions')} chosen actions, not of a grid; only grid journals replay")
    found = parse_journal(content, grid)
    rows = found.rows
    if not len(rows):
        raise DatasetError(f"{path}: no rows to replay")
    extra = {name: rows[:, n + 4 + k] for k, name in enumerate(header.get("columns", []))}
    meta.setdefault("max_displacement", float(config["max_displacement"]))
    rec = _of_dataset("collect journal", str(path), Dataset(rows[:, 1 : n + 1], rows[:, n + 1 : n + 4], meta, extra))
    rec.note = "" if found.problem is None else f"the journal stops at line {found.problem[0]}: {found.problem[1]}"
    return rec


def _of_dataset(kind: str, source: str, dataset: Dataset) -> Recording:
    """A dataset's rows, with its optional ``t`` and marker columns."""
    t, markers = dataset.t, dataset.markers
    return Recording(kind, source, dataset.actions, dataset.tips, dataset.rails, dataset.frame,
                     t=None if t is None else np.asarray(t, dtype=float), markers=markers, metadata=dict(dataset.metadata))

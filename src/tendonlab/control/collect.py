"""Dataset collection (thesis Algorithm 6), crash-safe and resumable.

Every combination of displacements ``0..max`` at ``step`` with at least one cable at zero is sent
to the robot, homing before each move and measuring after it (30,301 moves for 0.1 mm / 10 mm).

Crash safety: each measured row is appended to a journal ``OUT.partial`` (see
:mod:`tendonlab.control.journal`: every line carries a checksum, and the journal is locked while
a collection runs) and flushed to the operating system at once (so killing the process loses
nothing measured), and fsynced at least every ``fsync_interval`` seconds (bounding what a power cut
can lose). Started again with the same output and settings, the run checks the whole journal
before the first move and resumes at the first action not yet measured; every action ends up
measured exactly once. Only when all are done is ``OUT`` written (Parquet or CSV by its
extension, checked before the first move) and the journal removed.

Each row also records, as optional dataset columns (:data:`tendonlab.data.validation.OPTIONAL_COLUMNS`):
``t``, the seconds since the collection started (a resumed one counts from its first start);
``home_x/y/z``, the tip measured at home just before the move (``measure_home``: a shift of the
robot or of the tip marker shows as a jump in it, see :func:`tendonlab.data.checks.check_shifts`);
``frame``, the tracker's frame number of the measurement, for robots that have one (the bench);
and with ``markers=K`` the K backbone markers after the move (``m1_x..mK_z``, NaN where occluded).
"""

from __future__ import annotations

import hashlib
import logging
import time
from pathlib import Path
from typing import Callable

import numpy as np

from tendonlab.control.journal import Journal, check_tip, journal_path
from tendonlab.data import Dataset, DatasetError, now_iso, write_dataset
from tendonlab.data.formats import format_for_writing
from tendonlab.kinematics.grid import action_grid
from tendonlab.progress import Progress, note, progress_iter
from tendonlab.robots.base import Robot, RobotError

logger = logging.getLogger(__name__)


def _warn(message: str) -> None:
    logger.warning("%s", message)


def collect(
    robot: Robot,
    out,
    *,
    step: float = 0.1,
    max_displacement: float | None = None,
    actions: np.ndarray | None = None,
    metadata: dict | None = None,
    seed: int | None = None,
    progress: bool = True,
    fsync_interval: float = 1.0,
    repair: bool = False,
    log: Callable[[str], None] = _warn,
    overwrite: bool = False,
    measure_home: bool = True,
    markers: int = 0,
) -> Dataset:
    """Collect the grid (or ``actions`` ``(N, n)`` mm) on ``robot`` into ``out``; resumes an
    interrupted run of the same settings (robot name, ``step`` mm, ``max_displacement`` mm, the
    actions, ``seed``), refusing one of other settings. ``repair`` truncates a damaged journal
    to its last good line (``log`` says how many rows it dropped). The output's extension, the
    journal and its lock are checked before ``robot`` is connected (a no-op when it is) and moved.
    An existing ``out`` is refused unless ``overwrite``. A resumed run logs (level NOTE) how many
    rows were measured already; an interrupted one (Ctrl-C) says how many are kept and how to
    resume.
    ``measure_home``: measure the tip at home before each move (the ``home_x/y/z`` columns);
    ``markers``: how many backbone markers to record after each move (0: none).
    Returns the dataset written.

    Example::

        from tendonlab import make_robot
        with make_robot("sim:structure1", seed=0) as robot:
            data = collect(robot, "structure1.parquet", step=2.5, progress=False)   # 3-cable grid, 2.5 mm steps
        data.home_tips   # (N, 3) mm: the tip at home before each move
    """
    out = Path(out)
    if out.exists() and not overwrite:
        raise DatasetError(f"{out}: exists already; collection refuses to overwrite a dataset (pass --overwrite to replace it)")
    format_for_writing(out)
    limit = robot.rails.max_displacement if max_displacement is None else max_displacement
    if actions is None:
        actions = action_grid(robot.n_cables, step, limit)
    actions = robot.rails.check(np.asarray(actions, dtype=float), what="collection actions")
    if int(markers) != markers or markers < 0:
        raise ValueError(f"markers must be a whole number >= 0, got {markers!r}")
    columns = _columns(robot, measure_home, int(markers))
    config = {
        "robot": robot.name,
        "step": step,
        "max_displacement": limit,
        "n_actions": int(actions.shape[0]),
        "actions_sha256": _digest(actions),
        "seed": seed,
        "columns": columns,
    }
    journal = Journal.open(journal_path(out), out=out)
    try:
        if out.exists() and not overwrite:  # another collection finished it while this one waited to start
            raise DatasetError(f"{out}: exists already; collection refuses to overwrite a dataset (pass --overwrite to replace it)")
        found = journal.load(config, actions, repair=repair, log=log)
        robot.connect()  # a no-op when connected; only now that the output and journal are fine
        if found.state is not None:
            _restore(robot, found, journal)
        if found.header is None:
            meta = {**robot.describe(), "source": "tendonlab collect", "collection": config, **(metadata or {})}
            started = time.time()
            journal.start({"config": config, "metadata": meta, "started": now_iso(), "started_unix": started, "columns": columns})
        else:
            started = float(found.header.get("started_unix", time.time()))
        if found.later is not None:  # a repair that keeps the good rows after bad lines
            _remeasure(robot, journal, actions, found, columns, started)
        done = found.rows.shape[0] if found.later is None else int(max(found.bad[-1], found.later[-1, 0] if found.later.size else 0)) + 1
        if done:
            note(logger, "resuming the collection into %s: %d of %d rows measured already (journal %s)",
                 out, done, len(actions), journal.path)
        _measure(robot, journal, actions, done, progress, fsync_interval, columns, started)
        robot.home()
        dataset = _dataset_from_journal(journal, config, actions)
        dataset.metadata.update({"created": now_iso()})
        write_dataset(dataset, out, overwrite=overwrite)
        journal.remove()
    finally:
        journal.close()
    return dataset


def _remeasure(robot: Robot, journal: Journal, actions: np.ndarray, found, columns: list[str], started: float) -> None:
    """Measure the actions of a repaired journal's bad lines again, then write them back among
    the good rows after them, in order (:meth:`Journal.rewrite`)."""
    rows = [found.later] if found.later.size else []
    for i in found.bad:
        robot.home()
        home = check_tip(robot.measure(), f"{robot.name}: measurement at home before action {i}") if "home_x" in columns else None
        sent = robot.move(actions[i])
        what = f"{robot.name}: measurement of action {i} {sent.tolist()} (measured again)"
        tip = check_tip(robot.measure(), what)
        rows.append(np.concatenate([[i], sent, tip, _extra(robot, columns, started, home, what)])[None, :])
    merged = np.concatenate(rows)
    journal.rewrite(found.good_bytes, merged[np.argsort(merged[:, 0], kind="stable")], actions.shape[1])


def _columns(robot: Robot, measure_home: bool, markers: int) -> list[str]:
    """The optional columns a collection on ``robot`` records (see the module docstring)."""
    columns = ["t"]
    if type(robot).frame_number is not Robot.frame_number:  # a robot with a tracker that numbers frames
        columns.append("frame")
    if measure_home:
        columns += ["home_x", "home_y", "home_z"]
    return columns + [f"m{k}_{a}" for k in range(1, markers + 1) for a in "xyz"]


def _extra(robot: Robot, columns: list[str], started: float, home, what: str) -> list[float]:
    """The values of ``columns`` for the row just measured (``home``: the tip at home, or None)."""
    values = [time.time() - started]
    if "frame" in columns:
        number = robot.frame_number()
        values.append(float("nan") if number is None else float(number))
    if home is not None:
        values += list(home)
    k = sum(1 for c in columns if c.endswith("_x") and c.startswith("m"))
    if k:
        pts = np.asarray(robot.measure_markers(), dtype=float)
        if pts.shape != (k, 3) or np.isinf(pts).any():
            raise DatasetError(f"{what}: markers have shape {pts.shape} (finite or NaN), expected ({k}, 3)")
        values += pts.ravel().tolist()
    return values


def _measure(
    robot: Robot, journal: Journal, actions: np.ndarray, done: int, progress: bool, fsync_interval: float, columns: list[str], started: float
) -> None:
    """Home, (measure at home,) move and measure actions ``done..N-1``, appending each row to ``journal``."""
    bar = Progress(len(actions), initial=done, desc=f"collect on {robot.name}", unit="move", enabled=progress)
    last_sync = time.monotonic()
    measured = done
    try:
        if set(columns) <= {"t", "home_x", "home_y", "home_z"}:  # the tips alone: a robot that can answers in batches
            done = measured = _measure_batches(robot, journal, actions, done, bar, columns, started)
        for i in range(done, len(actions)):
            robot.home()
            home = check_tip(robot.measure(), f"{robot.name}: measurement at home before action {i}") if "home_x" in columns else None
            sent = robot.move(actions[i])
            what = f"{robot.name}: measurement of action {i} {sent.tolist()}"
            tip = check_tip(robot.measure(), what)
            journal.append(i, sent, tip, robot.snapshot(), _extra(robot, columns, started, home, what))
            measured = i + 1
            if time.monotonic() - last_sync > fsync_interval:
                journal.sync()
                last_sync = time.monotonic()
            bar.update(1)
    except KeyboardInterrupt:
        bar.close()
        journal.sync()
        note(logger, "collection interrupted after %d of %d rows; they are kept in %s: run the same command again to resume",
             measured, len(actions), journal.path)
        raise
    journal.sync()
    bar.close()


#: Rows per batch of a robot that measures in batches (a journal line each, synced per batch).
BATCH_ROWS = 1024


def _measure_batches(robot: Robot, journal: Journal, actions: np.ndarray, done: int, bar, columns: list[str],
                     started: float) -> int:
    """Actions ``done..`` in batches of :data:`BATCH_ROWS` while the robot answers them at once
    (:meth:`~tendonlab.robots.Robot.measure_many`: its tip depends on the command alone, so the
    homing between moves changes nothing); each row still one journal line. Returns the first
    action not measured (``len(actions)``, or ``done`` for a robot that cannot)."""
    home_too = "home_x" in columns
    while done < len(actions):
        chunk = actions[done : done + BATCH_ROWS]
        # The tip at home, measured before each move: the same for every row of such a robot.
        home = robot.measure_many(np.zeros((1, robot.n_cables))) if home_too else np.zeros((1, 3))
        tips = None if home is None else robot.measure_many(chunk)
        if tips is None:
            return done
        home = check_tip(home[0], f"{robot.name}: measurement at home before action {done}")
        state = robot.snapshot()  # the robot after the batch's last move, as after that row alone
        for j, tip in enumerate(tips):
            i = done + j
            what = f"{robot.name}: measurement of action {i} {chunk[j].tolist()}"
            extra = [time.time() - started] + (list(home) if home_too else [])
            journal.append(i, chunk[j], check_tip(tip, what), state, extra)
        journal.sync()
        bar.update(len(chunk))
        done += len(chunk)
    return done


def _restore(robot: Robot, found, journal: Journal) -> None:
    """Put ``robot`` into its state after the journal's last row (a simulated run resumes exactly)."""
    try:
        robot.restore(found.state)
    except RobotError as exc:
        raise DatasetError(f"{journal.path}: line {found.rows.shape[0] + 1}: {exc}") from None


def _digest(actions: np.ndarray) -> str:
    return hashlib.sha256(np.round(actions, 9).astype("<f8").tobytes()).hexdigest()[:16]


def _dataset_from_journal(journal: Journal, config: dict, actions: np.ndarray) -> Dataset:
    """The dataset of a complete journal, read back and checked once more."""
    found = journal.load(config, actions)
    n = actions.shape[1]
    if found.rows.shape[0] != actions.shape[0]:
        raise DatasetError(f"{journal.path}: holds {found.rows.shape[0]} rows for {actions.shape[0]} actions")
    rows = found.rows
    extra = {name: rows[:, n + 4 + k] for k, name in enumerate(found.header.get("columns", []))}
    return Dataset(rows[:, 1 : n + 1], rows[:, n + 1 : n + 4], dict(found.header["metadata"]), extra)


def run_actions(robot: Robot, actions, *, home_each: bool = True, progress: bool = False) -> np.ndarray:
    """Tip positions ``(N, 3)`` mm for actions ``(N, n)`` mm, homing before each move (Algorithm 6;
    ``home_each=False``: move from where the last action left the robot); in one batch on a robot
    that can (:meth:`~tendonlab.robots.Robot.measure_many`).

    Examples
    --------
    >>> from tendonlab import make_robot
    >>> np.round(run_actions(make_robot("cc"), [[0.0, 0.0, 0.0], [2.0, 0.0, 0.0]]), 2)
    array([[  0.  ,   0.  , 110.  ],
           [  0.  ,  14.49, 108.04]])
    """
    actions = robot.rails.check(np.atleast_2d(np.asarray(actions, dtype=float)), what="actions")
    # A robot whose tip depends on the command alone answers the whole batch at once (homing
    # between moves changes nothing there).
    batch = robot.measure_many(actions)
    if batch is not None:
        return batch
    tips = np.empty((actions.shape[0], 3))
    for i in progress_iter(range(actions.shape[0]), desc=f"moves on {robot.name}", unit="move", enabled=progress):
        if home_each:
            robot.home()
        robot.move(actions[i])
        tips[i] = robot.measure()
    return tips

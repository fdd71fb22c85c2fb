"""Dataset collection (thesis Algorithm 6), crash-safe and resumable.

Every combination of displacements ``0..max`` at ``step`` with at least one cable at zero is sent
to the robot, homing before each move and measuring after it (30,301 moves for 0.1 mm / 10 mm).

Crash safety: each measured row is appended to a journal ``OUT.partial`` and flushed to the
operating system at once (so killing the process loses nothing measured), and fsynced at least
every ``fsync_interval`` seconds (bounding what a power cut can lose). Started again with the same
output, the run checks the journal against the grid and resumes at the first action not yet
measured; every action ends up measured exactly once. Only when all are done is ``OUT`` written
(Parquet or CSV by its extension) and the journal removed.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import numpy as np

from tendonlab.data import Dataset, DatasetError, now_iso, write_dataset
from tendonlab.kinematics.grid import action_grid
from tendonlab.robots.base import Robot

JOURNAL_SUFFIX = ".partial"


def journal_path(out) -> Path:
    """The journal of a collection into ``out``: ``OUT.partial`` next to it."""
    out = Path(out)
    return out.with_name(out.name + JOURNAL_SUFFIX)


def collect(
    robot: Robot,
    out,
    *,
    step: float = 0.1,
    max_displacement: float | None = None,
    actions: np.ndarray | None = None,
    metadata: dict | None = None,
    progress: bool = True,
    fsync_interval: float = 1.0,
) -> Dataset:
    """Collect the grid (or ``actions``) on ``robot`` into ``out``; resumes an interrupted run."""
    out = Path(out)
    if out.exists():
        raise DatasetError(f"{out}: exists already; collection refuses to overwrite a dataset")
    limit = robot.rails.max_displacement if max_displacement is None else max_displacement
    if actions is None:
        actions = action_grid(robot.n_cables, step, limit)
    actions = robot.rails.check(np.asarray(actions, dtype=float), what="collection actions")
    config = {
        "robot": robot.name,
        "step": step,
        "max_displacement": limit,
        "n_actions": int(actions.shape[0]),
        "actions_sha256": _digest(actions),
    }
    journal = journal_path(out)
    done = _resume(journal, config, actions)
    meta = {**robot.describe(), "source": "tendonlab collect", "collection": config, **(metadata or {})}
    if done == 0:
        journal.parent.mkdir(parents=True, exist_ok=True)
        with open(journal, "w") as f:
            f.write(json.dumps({"config": config, "metadata": meta, "started": now_iso()}) + "\n")
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(actions), initial=done, desc=f"collect on {robot.name}", unit="move", smoothing=0.05)
    last_sync = time.monotonic()
    with open(journal, "a") as f:
        for i in range(done, len(actions)):
            robot.home()
            sent = robot.move(actions[i])
            tip = robot.measure()
            if not np.isfinite(tip).all():
                raise DatasetError(f"{robot.name}: measurement of action {i} {sent.tolist()} is not finite: {tip}")
            f.write(",".join([str(i), *map(repr, sent.tolist()), *map(repr, np.asarray(tip, float).tolist())]) + "\n")
            f.flush()
            if time.monotonic() - last_sync > fsync_interval:
                os.fsync(f.fileno())
                last_sync = time.monotonic()
            if bar is not None:
                bar.update(1)
        f.flush()
        os.fsync(f.fileno())
    if bar is not None:
        bar.close()
    robot.home()
    dataset = _dataset_from_journal(journal, actions)
    dataset.metadata.update({"created": now_iso()})
    write_dataset(dataset, out)
    journal.unlink()
    return dataset


def _digest(actions: np.ndarray) -> str:
    import hashlib

    return hashlib.sha256(np.round(actions, 9).astype("<f8").tobytes()).hexdigest()[:16]


def _resume(journal: Path, config: dict, actions: np.ndarray) -> int:
    """Rows already measured in ``journal`` (0 if none); refuses a journal of another run."""
    if not journal.exists():
        return 0
    with open(journal, "rb+") as f:
        content = f.read()
        if content and not content.endswith(b"\n"):
            # The process died mid-line: that measurement was never complete; measure it again.
            keep = content.rfind(b"\n") + 1
            f.truncate(keep)
            content = content[:keep]
    lines = content.decode().splitlines()
    if not lines:
        journal.unlink()
        return 0
    head = json.loads(lines[0])
    if head.get("config") != config:
        raise DatasetError(
            f"{journal}: journal of another collection ({head.get('config')}); this run is {config}. "
            "Move it away to start afresh."
        )
    for k, line in enumerate(lines[1:]):
        index = int(line.split(",", 1)[0])
        if index != k:
            raise DatasetError(f"{journal}: line {k + 2}: action index {index}, expected {k}: journal damaged")
    return len(lines) - 1


def _dataset_from_journal(journal: Path, actions: np.ndarray) -> Dataset:
    with open(journal) as f:
        head = json.loads(f.readline())
        rows = np.loadtxt(f, delimiter=",", ndmin=2)
    n = actions.shape[1]
    if rows.shape[0] != actions.shape[0] or not np.array_equal(rows[:, 0], np.arange(actions.shape[0])):
        raise DatasetError(f"{journal}: holds {rows.shape[0]} rows for {actions.shape[0]} actions")
    if not np.allclose(rows[:, 1 : n + 1], actions, atol=1e-9):
        bad = int(np.argmax(~np.isclose(rows[:, 1 : n + 1], actions, atol=1e-9).all(axis=1)))
        raise DatasetError(f"{journal}: line {bad + 2}: action {rows[bad, 1:n + 1]} is not grid action {actions[bad]}")
    return Dataset(rows[:, 1 : n + 1], rows[:, n + 1 :], dict(head["metadata"]))
def run_actions(robot: Robot, actions, *, home_each: bool = True, progress: bool = False) -> np.ndarray:
    """Tip positions ``(N, 3)`` for actions ``(N, n)``, homing before each move (Algorithm 6)."""
    actions = robot.rails.check(np.atleast_2d(np.asarray(actions, dtype=float)), what="actions")
    tips = np.empty((actions.shape[0], 3))
    iterator = range(actions.shape[0])
    if progress:
        from tqdm import tqdm

        iterator = tqdm(iterator, desc=f"moves on {robot.name}", unit="move")
    for i in iterator:
        if home_each:
            robot.home()
        robot.move(actions[i])
        tips[i] = robot.measure()
    return tips

"""Soak: a full 30,301-move collection through the virtual bench with faults, killed and resumed.

    python benchmarks/soak_bench.py [--step 0.1] [--fault-rate 0.01] [--kills 0.3,0.7] [--transport tcp|pty] [--out DIR]

The virtual bench (PLC on TCP or a pty, instant motors, NatNet stream) runs in this process; the
collection runs as ``tendonlab collect --robot bench:socket://... --tracker natnet:...`` in a
child process, which is killed (SIGKILL) when the journal holds each fraction of ``--kills`` of
the grid, and started again with the same command until it finishes. Every reply line of the
PLC is faulted with probability ``--fault-rate`` (all kinds: garbage, corrupt, truncate, lost,
wrongseq, unknown, stall, disconnect; garbage and corrupt put bytes of 0x80 and above on the line),
so about twice that fraction of exchanges (a command and its ACK + DONE) is hit, and what the PC
sends is hit by ``noise_in`` at the same rate. On TCP a second program tries to take the bench
every ``--intrude-s`` s (OPEN with its own token, MOVE with it and without one), sends the
collection's own next lines with its token from its own connection (the token thief: HOME and MOVE
with the number the collection uses next, CLOSE) and replays old MOVE lines of the
collection on the wire; every one must be refused, and no row may be wrong. The NatNet server restarts
(silent ``--natnet-down`` s, frame numbers from 1) when the journal holds each fraction of
``--natnet-restarts``.

Checks (the run fails loudly if one does not hold): the dataset reads back valid, holds every
grid action exactly once in order; the PLC executed no command twice in a row and at most one
extra move per kill (the move in flight when the process died); every recorded tip is within
1 mm (10 sigma of the 0.1 mm tracker noise) of the true tip of the last execution of its action.
Prints a JSON report.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from tendonlab.bench import protocol as P
from tendonlab.control.collect import journal_path
from tendonlab.data import read_dataset
from tendonlab.kinematics.grid import action_grid
from tendonlab.virtual.bench import VirtualBench


def _uptime() -> str:
    try:
        return " ".join(Path("/proc/loadavg").read_text().split()[:3])
    except OSError:
        return "?"


class Intruder:
    """A second program on the TCP bench: every ``period`` s it connects, tries to OPEN a session
    of its own, to MOVE with its token and with none, and replays an old MOVE line of the
    collection (``seen``: the commands the PLC received), while ``held()`` (the collection holds
    the session; between a kill and the resume nobody does, and taking the bench is allowed then). Counts the replies; ``executed``: the
    replies that were not an error (must stay 0)."""

    def __init__(self, host: str, port: int, seen: list, period: float, held, session) -> None:
        self.host, self.port, self.seen, self.period, self.held, self.session = host, port, seen, period, held, session
        self.attempts = self.refused = self.replays = self.replays_refused = self.thefts = self.thefts_refused = 0
        self.executed: list[str] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="intruder", daemon=True)

    def __enter__(self) -> "Intruder":
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)

    def _ask(self, sock, reader, line: bytes, *, refused_verbs=("ERR",)) -> P.Message | None:
        sock.sendall(line)
        deadline = time.monotonic() + 1.0
        while time.monotonic() < deadline:
            sock.settimeout(max(0.01, deadline - time.monotonic()))
            try:
                data = sock.recv(4096)
            except TimeoutError:
                return None
            if not data:
                return None
            for msg in reader.feed(data):
                if msg.seq == P.decode(line).seq:
                    return msg
        return None

    def _run(self) -> None:
        token, seq = "EVIL0001", 1
        while not self._stop.wait(self.period):
            try:
                with socket.create_connection((self.host, self.port), timeout=1.0) as sock:
                    reader = P.LineReader()
                    tries = [
                        P.encode(seq, P.OPEN, session=token),
                        P.encode(seq + 1, P.MOVE, "+5.0000", "-5.0000", "+0.0000", session=token),
                        P.encode(seq + 2, P.MOVE, "-5.0000", "+5.0000", "+0.0000"),
                    ]
                    seq += 3
                    for line in tries:
                        if not self.held():
                            break
                        reply = self._ask(sock, reader, line)
                        if reply is None:
                            continue  # a faulted reply: the PLC's log says whether it moved
                        self.attempts += 1
                        if reply.verb == "ERR":
                            self.refused += 1
                        elif reply.verb in (P.ACK, P.DONE, P.OPEN) and self.held():  # obeyed (not a faulted reply, no kill in between)
                            self.executed.append(f"{line!r} -> {reply.raw}")
                    current = self.session()
                    if current and self.held():
                        # The token thief: the collection's token and its next number, from this connection.
                        # (No OPEN: while a disconnect fault has released the session, the bench is free and
                        # anyone may open it, the token's holder too; the unit tests cover OPEN while held.)
                        n = max((m.seq for m in list(self.seen)[-50:] if m.session == current), default=0) + 1
                        for line in (P.encode(n, P.HOME, session=current),
                                     P.encode(n, P.MOVE, "+2.0000", "+0.0000", "+0.0000", session=current),
                                     P.encode(n + 1, P.CLOSE, session=current)):
                            if not self.held():
                                break
                            reply = self._ask(sock, reader, line)
                            if reply is None or self.session() != current:
                                continue  # a faulted reply, or a kill in between
                            self.thefts += 1
                            if reply.verb == "ERR" and reply.fields[:1] == ("SESSION",):  # HELD (NONE in a reconnect's gap)
                                self.thefts_refused += 1
                            elif reply.verb in (P.ACK, P.DONE, P.OPEN, P.CLOSE):
                                self.executed.append(f"theft {line!r} -> {reply.raw}")
                    moves = [m for m in list(self.seen) if m.verb == P.MOVE and m.session == current]
                    if len(moves) > 20 and self.held():
                        old = moves[-20]  # well behind the collection: an old sequence number
                        reply = self._ask(sock, reader, P.encode(old.seq, old.verb, *old.fields, session=old.session))
                        if reply is not None:
                            self.replays += 1
                            if reply.verb == "ERR" and reply.fields[:1] in (("OLD",), ("SESSION",)):
                                self.replays_refused += 1  # another connection's line: SESSION (OLD on its own)
                            elif reply.verb in (P.ACK, P.DONE):  # executed again (a faulted reply is neither)
                                self.executed.append(f"replay {old.raw} -> {reply.raw}")
            except OSError:
                continue  # the PLC dropped the connection (a disconnect fault): try again later


def journal_rows(journal: Path) -> int:
    """Rows in a collection journal (its header line not counted; 0 if there is none)."""
    return journal.read_text().count("\n") - 1 if journal.exists() else 0


def run_killed_and_resumed(cmd: list, journal: Path, total: int, kills: list, on_rows=None) -> list[dict]:
    """Run ``cmd`` (a collection into ``journal``'s dataset), SIGKILL it when the journal holds each
    fraction of ``kills`` of the ``total`` rows, and start it again until it finishes; ``on_rows(rows)``
    is called at every poll. Returns one ``{seconds, killed_at_row, returncode}`` per run."""
    runs, pending = [], list(kills)
    while True:
        t0 = time.perf_counter()
        # stderr to a file: the driver's retry warnings of a long run would fill a pipe and block the child
        err = tempfile.TemporaryFile(mode="w+")
        child = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=err, text=True)
        killed_at = None
        while child.poll() is None:
            time.sleep(0.2)
            rows = journal_rows(journal)
            if on_rows is not None:
                on_rows(rows)
            if pending and rows >= pending[0] * total:
                os.kill(child.pid, signal.SIGKILL)
                killed_at = rows
                pending.pop(0)
        child.wait()
        err.seek(0)
        stderr = err.read()
        err.close()
        runs.append({"seconds": round(time.perf_counter() - t0, 1), "killed_at_row": killed_at, "returncode": child.returncode})
        print(f"[soak] run {len(runs)}: {runs[-1]}", file=sys.stderr, flush=True)
        if killed_at is None:
            if child.returncode != 0:
                raise SystemExit(f"collection failed: {stderr.strip()[-2000:]}")
            return runs


def soak_setup(args, prefix: str) -> tuple[Path, Path, np.ndarray, list[float]]:
    """The soak's dataset ``soak.parquet`` in ``args.out`` (default a new temporary folder named
    ``prefix...``; refused when it exists), its collection journal, the grid of ``args.step`` mm
    ``(N, 3)`` and the kill fractions of ``args.kills``."""
    out_dir = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix=prefix))
    out_dir.mkdir(parents=True, exist_ok=True)
    out = out_dir / "soak.parquet"
    if out.exists():
        raise SystemExit(f"{out} exists; choose another --out")
    kills = [float(k) for k in args.kills.split(",") if k.strip()]
    return out, journal_path(out), action_grid(3, args.step, 10.0), kills


def collect_command(bench, args, out: Path) -> list[str]:
    """``tendonlab collect`` of the ``args.step`` grid from ``bench`` (its link options ``args.link``,
    its NatNet stream) into ``out``, as the soak runs it in a child process."""
    return [
        sys.executable, "-m", "tendonlab", "collect", "--robot", f"bench:{bench.url}?{args.link}",
        "--tracker", bench.natnet_spec, "--out", str(out), "--no-progress", "--step", str(args.step),
    ]


def check_collection(out: Path, journal: Path, grid: np.ndarray, moves: list, kills: list) -> dict:
    """The checks of the collected dataset against the PLC's log (``moves``: its executed MOVEs):
    it reads back valid (shapes, finite, rails, no action twice), its journal is gone, it holds
    every grid action once in order, the PLC moved at most once more per kill (the move in flight
    when the process died), and every recorded tip is within 1 mm (10 sigma of the 0.1 mm tracker
    noise) of the true tip of the last execution of its action. Fails loudly if a check does not
    hold; returns what the report says of it: rows, extra moves, wrong rows, tip errors (mm)."""
    ds = read_dataset(out)
    assert not journal.exists(), "journal left behind"
    assert np.allclose(ds.actions, grid), "dataset actions are not the grid, in order"
    extra = len(moves) - len(grid)
    assert 0 <= extra <= len(kills), f"{extra} extra moves for {len(kills)} kills"
    truth = {tuple(np.round(e.position, 3)): np.array(e.tip) for e in moves}
    err = np.array([np.linalg.norm(t - truth[tuple(np.round(a, 3))]) for a, t in zip(ds.actions, ds.tips)])
    wrong = int((err >= 1.0).sum())
    assert wrong == 0, f"{wrong} wrong rows; row {int(err.argmax())}: tip {err.max():.2f} mm from the pose the PLC was in"
    return {"rows": len(ds), "extra_moves_after_kills": extra, "wrong_rows": wrong,
            "max_tip_error_mm": round(float(err.max()), 3), "mean_tip_error_mm": round(float(err.mean()), 3)}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--step", type=float, default=0.1, help="grid step, mm (0.1: 30,301 moves)")
    parser.add_argument("--fault-rate", type=float, default=0.01, help="probability a PLC reply line is faulted")
    parser.add_argument("--kills", default="0.3,0.7", help="fractions of the grid at which the collection is killed")
    parser.add_argument("--frame-rate", type=float, default=500.0, help="NatNet frame rate, Hz")
    parser.add_argument("--link", default="ack_timeout=0.15&done_margin=0.2&retries=8", help="bench SPEC link options")
    parser.add_argument("--transport", choices=("tcp", "pty"), default="tcp", help="the PLC's link (default tcp)")
    parser.add_argument("--intrude-s", type=float, default=0.5, help="s between a second program's attempts (TCP; 0: none)")
    parser.add_argument("--natnet-restarts", default="0.5", help="fractions of the grid at which the NatNet server restarts")
    parser.add_argument("--natnet-down", type=float, default=0.3, help="s the restarting NatNet server is silent")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=None, help="folder for the dataset and report (default: a temporary one)")
    args = parser.parse_args()

    out, journal, grid, kills = soak_setup(args, "tendonlab-soak-")
    restarts = [float(k) for k in args.natnet_restarts.split(",") if k.strip()]
    load_before = _uptime()
    started = time.perf_counter()
    with VirtualBench(
        "sim:structure1", seed=args.seed, speed=None, fault_rate=args.fault_rate, stall_s=0.3, disconnect_s=0.2,
        frame_rate=args.frame_rate, transport=args.transport,
    ) as bench, contextlib.ExitStack() as stack:
        seen: list = []
        handle = bench.plc.handle
        bench.plc.handle = lambda msg, now, channel=None: (seen.append(msg), handle(msg, now, channel))[1]
        intruder = None
        if args.transport == "tcp" and args.intrude_s > 0:
            intruder = stack.enter_context(Intruder(bench.host, bench.port, seen, args.intrude_s,
                                                       held=lambda: bench.plc.session not in (None, "EVIL0001"),
                                                       session=lambda: bench.plc.session))
        pending_restarts = list(restarts)

        def restart_natnet(rows: int) -> None:
            if pending_restarts and rows >= pending_restarts[0] * len(grid):
                pending_restarts.pop(0)
                bench.natnet_server.restart(down_s=args.natnet_down)
                print(f"[soak] NatNet server restarted at row {rows}", file=sys.stderr, flush=True)

        runs = run_killed_and_resumed(collect_command(bench, args, out), journal, len(grid), kills, on_rows=restart_natnet)
        wall = time.perf_counter() - started
        log = list(bench.plc.log)
        stats = bench.stats()
        natnet_restarts = bench.natnet_server.restarts
    intrusion = None
    if intruder is not None:
        assert not intruder.executed, f"a second program was obeyed: {intruder.executed[:3]}"
        intrusion = {"attempts": intruder.attempts, "refused": intruder.refused, "replays": intruder.replays,
                     "replays_refused": intruder.replays_refused, "token_thefts": intruder.thefts,
                     "token_thefts_refused": intruder.thefts_refused}

    doubles = sum(1 for a, b in zip(log, log[1:]) if a.seq == b.seq)
    assert doubles == 0, f"{doubles} commands executed twice"
    checks = check_collection(out, journal, grid, [e for e in log if e.verb == "MOVE"], kills)
    assert natnet_restarts == len(restarts), f"{natnet_restarts} NatNet restarts of {len(restarts)}"
    exchanges = stats["moves_executed"] + stats["homes_executed"]
    report = {
        "transport": args.transport,
        "grid_moves": len(grid),
        **checks,
        "runs": runs,
        "wall_s": round(wall, 1),
        "ms_per_move": round(1000 * wall / len(grid), 2),
        "fault_rate_per_reply": args.fault_rate,
        "faults_injected": stats["faults_injected"],
        "faults_total": stats["faults_total"],
        "exchanges": exchanges,
        "faulted_exchange_fraction": round(stats["faults_total"] / exchanges, 4),
        "duplicates_answered": stats["duplicates_answered"],
        "commands_executed_twice": doubles,
        "fault_kinds": list(bench.faults),
        "second_program": intrusion,
        "natnet_restarts": natnet_restarts,
        "bench": stats,
        "loadavg_before": load_before,
        "loadavg_after": _uptime(),
        "dataset": str(out),
    }
    print(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())

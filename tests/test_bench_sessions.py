"""One controlling session per PLC, sequence numbers that only move forward, and line noise of
any byte value: the cases of the line probe (two programs on one TCP bench, a replayed older
number, non-ASCII bytes on both sides, ``serve --port 99999``)."""

from __future__ import annotations

import socket

import numpy as np
import pytest
import serial

from tendonlab.bench import protocol as P
from tendonlab.bench.link import BenchError, PLCError, PLCIdentity
from tendonlab.cli import main
from tendonlab.robots import make_robot
from tendonlab.robots.bench import BenchRobot
from tendonlab.virtual.bench import VirtualBench
from tendonlab.virtual.faults import FaultyLink
from tendonlab.virtual.plc import VirtualPLC

FAST = dict(ack_timeout=0.1, done_margin=0.15, retries=8, reconnect_timeout=3.0, session_wait=0.3)
A, B = "AAAA0001", "BBBB0002"


def send(p: VirtualPLC, line: bytes, now: float = 0.0, channel=None) -> list[P.Message]:
    return [P.decode(r) for r in p.handle(P.decode(line), now, channel)]


def move(seq: int, *travel: str, session: str = A) -> bytes:
    return P.encode(seq, P.MOVE, *travel, session=session)


# ------------------------------------------------------------------------ the PLC's logic
def test_a_second_session_is_refused_without_learning_the_holder_s_token_and_may_only_read():
    p = VirtualPLC(make_robot("cc"), speed=None)
    assert [r.verb for r in send(p, P.encode(1, P.OPEN, session=A), channel=1)] == ["OPEN"]
    (refused,) = send(p, P.encode(1, P.OPEN, session=B), channel=2)
    assert (refused.verb, refused.fields, refused.session) == ("ERR", ("SESSION", "HELD"), B)
    (refused,) = send(p, move(2, "+1.0000", "+0.0000", "+0.0000", session=B), channel=2)
    assert refused.fields == ("SESSION", "HELD")
    (stat,) = send(p, P.encode(3, P.STATUS, session=B), channel=2)  # reading is allowed
    assert stat.verb == "STAT" and stat.session == B
    (nobody,) = send(p, P.encode(4, P.MOVE, "+1.0000", "+0.0000", "+0.0000"), channel=2)  # no token at all
    assert nobody.fields == ("SESSION", "HELD")
    assert p.steps.tolist() == [0, 0, 0] and p.stats.refused_sessions == 3
    # The holder moves; CLOSE releases, then the other program may open.
    assert [r.verb for r in send(p, move(2, "+1.0000", "+0.0000", "+0.0000"), channel=1)] == ["ACK", "DONE"]
    (bad_close,) = send(p, P.encode(5, P.CLOSE, session=B), channel=2)
    assert bad_close.fields == ("SESSION", "HELD")
    assert [r.verb for r in send(p, P.encode(3, P.CLOSE, session=A), channel=1)] == ["CLOSE"]
    (none_open,) = send(p, move(4, "+1.0000", "+0.0000", "+0.0000"), channel=1)
    assert none_open.fields == ("SESSION", "NONE")
    assert [r.verb for r in send(p, P.encode(6, P.OPEN, session=B), channel=2)] == ["OPEN"]
    # No reply ever carried another program's token.
    assert A.encode() not in b"".join(p.handle(P.decode(P.encode(7, P.OPEN, session="C")), 0.0, 3))


def test_the_holder_s_token_from_another_connection_moves_nothing_and_takes_nothing():
    """The token thief: MOVE, HOME, OPEN and CLOSE carrying the holder's token on a second
    connection are refused; the holder keeps its session and its motion's DONE."""
    p = VirtualPLC(make_robot("cc"), speed=1.0)
    send(p, P.encode(1, P.OPEN, session=A), channel=1)
    assert [r.verb for r in send(p, move(2, "+1.0000", "+0.0000", "+0.0000"), now=0.0, channel=1)] == ["ACK"]
    for line in (move(3, "+1.0000", "+0.0000", "+0.0000"), P.encode(3, P.HOME, session=A),
                 move(2, "+1.0000", "+0.0000", "+0.0000"),  # the holder's own line, replayed elsewhere
                 P.encode(3, P.CLOSE, session=A), P.encode(3, P.OPEN, session=A)):
        (reply,) = send(p, line, now=0.1, channel=2)
        assert (reply.verb, reply.fields) == ("ERR", ("SESSION", "HELD")), line
    assert p.session == A and p.poll(1.5, channel=2) == []
    done = [P.decode(r) for r in p.poll(1.5, channel=1)]
    assert [(d.verb, d.seq) for d in done] == [("DONE", 2)]
    assert p.position_mm.tolist() == [1.0, 0.0, 0.0] and p.stats.executed_moves == 1


def test_a_closed_connection_releases_the_session_and_the_program_resumes_on_its_new_one():
    p = VirtualPLC(make_robot("cc"), speed=1.0)
    send(p, P.encode(1, P.OPEN, session=A), channel=1)
    line = move(2, "+1.0000", "+0.0000", "+0.0000")
    assert [r.verb for r in send(p, line, now=0.0, channel=1)] == ["ACK"]
    # A new connection cannot take the session while the old one holds it, not even with its token ...
    assert send(p, P.encode(3, P.OPEN, session=A), now=0.1, channel=2)[0].fields == ("SESSION", "HELD")
    p.release(1)  # ... the old connection's close releases it; the same program opens it on the new one.
    assert p.session is None
    assert [r.verb for r in send(p, P.encode(3, P.OPEN, session=A), now=0.1, channel=2)] == ["OPEN"]
    assert [r.verb for r in send(p, line, now=0.2, channel=2)] == ["ACK"]  # the retry: not executed again
    done = [P.decode(r) for r in p.poll(1.0, channel=2)]  # the DONE goes to the new connection
    assert [(d.verb, d.session, d.seq) for d in done] == [("DONE", A, 2)]
    assert p.poll(1.0, channel=1) == [] and p.stats.executed_moves == 1
    p.release(2)
    assert p.session is None  # released: another program may open now
    assert [r.verb for r in send(p, P.encode(1, P.OPEN, session=B), channel=3)] == ["OPEN"]


def test_a_silent_session_lapses_after_its_lease_but_never_during_a_motion():
    p = VirtualPLC(make_robot("cc"), speed=1.0, lease=2.0)
    send(p, P.encode(1, P.OPEN, session=A), now=0.0, channel=1)
    assert [r.verb for r in send(p, move(2, "+5.0000", "+0.0000", "+0.0000"), now=0.0, channel=1)] == ["ACK"]
    # The 5 s motion outlives the lease: the session holds until 2 s after its end.
    assert send(p, P.encode(1, P.OPEN, session=B), now=4.0, channel=2)[0].fields == ("SESSION", "HELD")
    assert send(p, P.encode(1, P.OPEN, session=B), now=6.9, channel=2)[0].fields == ("SESSION", "HELD")
    # Any line of the holder renews the lease: STATUS is the heartbeat.
    assert send(p, P.encode(3, P.STATUS, session=A), now=6.95, channel=1)[-1].verb == "STAT"
    assert send(p, P.encode(1, P.OPEN, session=B), now=8.9, channel=2)[0].fields == ("SESSION", "HELD")
    # Silent for longer than the lease: another program may take the bench.
    assert [r.verb for r in send(p, P.encode(1, P.OPEN, session=B), now=9.0, channel=2)] == ["OPEN"]
    assert p.stats.leases_expired == 1
    (late,) = send(p, move(4, "+1.0000", "+0.0000", "+0.0000"), now=9.1, channel=1)
    assert late.fields == ("SESSION", "HELD") and p.position_mm.tolist() == [5.0, 0.0, 0.0]
    with pytest.raises(ValueError, match="lease must be > 0 s"):
        VirtualPLC(make_robot("cc"), lease=0.0)


def test_a_replayed_older_sequence_number_is_answered_with_an_error_never_executed():
    p = VirtualPLC(make_robot("cc"), speed=None)
    send(p, P.encode(1, P.OPEN, session=A))
    old = move(1682, "+2.0000", "+0.0000", "+0.0000")
    send(p, old)
    send(p, move(1683, "+1.0000", "+0.0000", "+0.0000"))
    assert p.steps.tolist() == [1200, 0, 0]  # 3 mm
    (reply,) = send(p, old)  # the probe: 1682 after 1683 moved runner 1 from +2 to +3 mm
    assert (reply.seq, reply.verb, reply.fields) == (1682, "ERR", ("OLD", "1683"))
    (reply,) = send(p, move(1000, "+1.0000", "+0.0000", "+0.0000"))
    assert reply.fields == ("OLD", "1683")
    assert p.steps.tolist() == [1200, 0, 0] and p.stats.executed_moves == 2
    # The last command's resend is still answered with its recorded reply.
    (again,) = send(p, move(1683, "+1.0000", "+0.0000", "+0.0000"))
    assert again.verb == "DONE" and again.fields == ("+3.0000", "+0.0000", "+0.0000")


def test_sequence_numbers_never_wrap_so_no_line_of_a_session_is_ever_replayed():
    p = VirtualPLC(make_robot("cc"), speed=None)
    send(p, P.encode(1, P.OPEN, session=A))
    first = move(100, "+0.5000", "+0.0000", "+0.0000")
    send(p, first)
    # The probe of protocol 1.1: 100 replayed after 32,868 was executed counted as new (the window wrapped).
    for seq in (32_868, 65_535, 65_536, 10**12):
        assert [r.verb for r in send(p, move(seq, "+0.5000", "+0.0000", "+0.0000"))] == ["ACK", "DONE"], seq
    for stale in (100, 32_868, 65_536, 1):
        (reply,) = send(p, move(stale, "+0.5000", "+0.0000", "+0.0000") if stale != 100 else first)
        assert reply.fields == ("OLD", str(10**12)), stale
    assert p.stats.executed_moves == 5 and p.position_mm.tolist() == [2.5, 0.0, 0.0]
    assert P.next_seq(65_535) == 65_536
    with pytest.raises(P.ProtocolError, match="never wrap"):
        P.next_seq(P.SEQ_MAX)
    with pytest.raises(P.ProtocolError, match="outside 0"):
        P.decode(P.encode(P.SEQ_MAX + 1, P.MOVE, session=A))


@pytest.mark.parametrize("byte", [0x80, 0xC3, 0xFF, 0x00, 0x07])
def test_a_non_ascii_byte_makes_a_corrupt_line_that_is_dropped(byte):
    line = bytearray(P.encode(3, P.DONE, "+1.0000", "+0.0000", "+0.0000", session=A))
    line[15] = byte
    with pytest.raises(P.ProtocolError, match=f"byte 0x{byte:02X} at column 16 is not printable ASCII"):
        P.decode(bytes(line))
    reader = P.LineReader()
    assert reader.feed(bytes(line) + P.encode(4, P.ACK, session=A)) == [P.decode(P.encode(4, P.ACK, session=A))]
    assert reader.bad_lines == 1 and "not printable ASCII" in reader.last_error
    with pytest.raises(P.ProtocolError, match="not ASCII"):
        P.checksum("1,ID\u00e9")
    with pytest.raises(P.ProtocolError, match="session token"):
        P.decode(b"$A-B:1,ID*" + P.checksum("A-B:1,ID").encode() + b"\n")


def test_the_corrupt_fault_flips_all_eight_bits():
    with VirtualBench("cc", speed=None, natnet=False, seed=0) as bench:
        link = FaultyLink(bench, lambda data: None, False)
        line = P.encode(7, P.DONE, "+1.0000", "+0.0000", "+0.0000", session=A)
        flipped = set()
        for _ in range(400):
            out = link._faulted("corrupt", line, 0.0)
            (i,) = [k for k in range(len(line)) if out[k] != line[k]]
            flipped.add((out[i] ^ line[i]).bit_length() - 1)
        assert flipped == set(range(8))


# ---------------------------------------------------------------------- over the serial path
def test_two_programs_on_one_tcp_bench():
    """The probe: two collections at once on socket://; the second is refused, the first's rows
    stay right, and once the first closes the second may drive."""
    with VirtualBench("cc", speed=None, natnet=False) as bench:
        with BenchRobot(bench.url, **FAST) as first:
            first.move([1.0, 0.0, 0.0])
            second = BenchRobot(bench.url, **FAST)
            with pytest.raises(PLCError, match="another program controls this bench; stop it first") as info:
                second.connect()
            assert info.value.code == "SESSION" and not second.link.is_open
            assert first.link.session not in str(info.value)  # the holder's token is never told
            first.move([2.0, 1.0, 0.0])  # the first program is undisturbed
            np.testing.assert_allclose(bench.plc.position_mm, [2.0, 1.0, 0.0])
            # A second program may watch: ID and STATUS are read-only.
            watcher = BenchRobot(bench.url, **FAST).link
            watcher.open()
            try:
                assert watcher.status()["position_mm"] == [2.0, 1.0, 0.0]
            finally:
                watcher.close()
            assert first.link.stats.reconnects == 0
        with BenchRobot(bench.url, **FAST) as second:  # released by the first's close
            second.move([0.0, 0.0, 3.0])
        np.testing.assert_allclose(bench.plc.position_mm, [0.0, 0.0, 3.0])
        assert bench.plc.stats.executed_moves == 3


def test_a_crashed_program_s_connection_releases_the_session():
    with VirtualBench("cc", speed=None, natnet=False) as bench:
        crashed = BenchRobot(bench.url, **FAST)
        crashed.connect()
        crashed.move([1.0, 0.0, 0.0])
        crashed.link._port.close()  # no CLOSE: the process died
        with BenchRobot(bench.url, **FAST) as restarted:
            restarted.move([2.0, 0.0, 0.0])
        np.testing.assert_allclose(bench.plc.position_mm, [2.0, 0.0, 0.0])


def test_the_driver_ignores_a_done_of_another_session():
    with VirtualBench("cc", speed=None, natnet=False) as bench, BenchRobot(bench.url, **FAST) as robot:
        original = bench.plc.handle
        forged = []

        def handle(msg, now, channel=None):
            out = original(msg, now, channel)
            if msg.verb == P.MOVE and not forged:  # the first answer carries another token
                forged.append(True)
                return [P.encode(m.seq, m.verb, *m.fields, session=B) for m in map(P.decode, out)]
            return out

        bench.plc.handle = handle
        robot.move([1.5, 0.0, 0.0])
        assert robot.link.stats.stale_replies >= 2 and robot.link.stats.resends >= 1
        np.testing.assert_allclose(bench.plc.position_mm, [1.5, 0.0, 0.0])
        assert bench.plc.stats.executed_moves == 1


def test_driver_numbering_continues_past_65535():
    with VirtualBench("cc", speed=None, natnet=False) as bench:
        bench.plc.last_seq = 65533
        with BenchRobot(bench.url, **FAST) as robot:
            for k in range(5):
                robot.move([k + 1.0, 0.0, 0.0])
        assert [e.seq for e in bench.plc.log] == [65534, 65535, 65536, 65537, 65538]  # after STATUS's last, never wrapping


def test_a_replayed_older_line_on_the_wire_is_refused():
    with VirtualBench("cc", speed=None, natnet=False) as bench, BenchRobot(bench.url, **FAST) as robot:
        seen = []
        original = bench.plc.handle
        bench.plc.handle = lambda msg, now, channel=None: (seen.append(msg), original(msg, now, channel))[1]
        robot.move([2.0, 0.0, 0.0])
        robot.move([3.0, 0.0, 0.0])
        old = next(m for m in seen if m.verb == P.MOVE)
        with socket.create_connection((bench.host, bench.port), timeout=2.0) as sock:
            sock.sendall(f"{old}*{P.checksum(old.raw)}\n".encode())
            reply = P.decode(sock.makefile("rb").readline())
        assert (reply.verb, reply.fields) == ("ERR", ("SESSION", "HELD"))  # another connection: refused before its number
        np.testing.assert_allclose(bench.plc.position_mm, [3.0, 0.0, 0.0])
        assert bench.plc.stats.executed_moves == 2
        robot.move([1.0, 0.0, 0.0])  # the driver goes on


@pytest.mark.parametrize("transport", ["tcp", "pty"])
def test_non_ascii_bytes_from_the_pc_do_not_kill_the_plc(transport):
    with VirtualBench("cc", speed=None, natnet=False, transport=transport) as bench:
        port = serial.serial_for_url(bench.url, timeout=1.0)
        try:
            bad = bytearray(P.encode(1, P.ID, session=A))
            bad[5] = 0xE9
            for _ in range(3):
                port.write(bytes(bad))
                assert P.decode(port.readline()).fields[0] in ("CHECKSUM", "MALFORMED")
            port.write(P.encode(2, P.ID, session=A))
            assert P.decode(port.readline()).verb == "ID"  # the same connection still answers
        finally:
            port.close()
        with BenchRobot(bench.url, **FAST) as robot:
            robot.move([1.0, 0.0, 0.0])


@pytest.mark.parametrize("transport", ["tcp", "pty"])
def test_non_ascii_bytes_in_replies_are_retried(transport):
    with VirtualBench("cc", speed=None, natnet=False, transport=transport) as bench:
        with BenchRobot(bench.url, **FAST) as robot:
            hit = []

            def faulted(self, kind, line, now):
                data = bytearray(line)
                data[len(data) // 2] |= 0x80
                hit.append(kind)
                return bytes(data)

            real_draw, real_faulted = bench._draw_fault, FaultyLink._faulted
            bench._draw_fault = lambda: "corrupt" if len(hit) < 4 else None
            FaultyLink._faulted = faulted
            try:
                robot.move([1.0, 2.0, 0.0])
                robot.move([0.5, 0.0, 3.0])
            finally:
                bench._draw_fault, FaultyLink._faulted = real_draw, real_faulted
            assert len(hit) == 4 and robot.link.stats.bad_lines == 4
        np.testing.assert_allclose(bench.plc.position_mm, [0.5, 0.0, 3.0])
        assert bench.plc.stats.executed_moves == 2


def test_serve_with_a_port_out_of_range_is_a_clear_error(capsys):
    with pytest.raises(SystemExit) as info:
        main(["bench", "serve", "--port", "99999", "--duration", "0"])
    assert info.value.code == 2
    assert "--port: 99999 is outside the TCP port range 0..65535" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["bench", "serve", "--natnet-port", "-1", "--duration", "0"])
    assert "--natnet-port: -1 is outside the TCP port range" in capsys.readouterr().err
    with pytest.raises(ValueError, match="port 99999: outside the TCP port range 0..65535"):
        VirtualBench("cc", port=99999)


def test_a_plc_without_sessions_is_refused():
    with VirtualBench("cc", speed=None, natnet=False) as bench:
        robot = BenchRobot(bench.url, **FAST)
        robot.link.identify = lambda: PLCIdentity("old-firmware", "1.0", 3, 8.0, 3200, 10.0, None)
        with pytest.raises(BenchError, match="speaks protocol 1.0, this driver needs 1.2"):
            robot.connect()
        assert not robot.link.is_open
        robot.link.identify = lambda: PLCIdentity("firmware-1.1", "1.1", 3, 8.0, 3200, 10.0, None)
        with pytest.raises(BenchError, match="on an older PLC another program could move the robot"):
            robot.connect()


# ------------------------------------------------------------------ intruders on the bench
def _intrude(bench: VirtualBench, robot: BenchRobot, stop, replies: list) -> None:
    """A second connection that knows the collect's token and keeps sending its next line:
    HOME and a MOVE of 2 mm with the number the collect will use next (the probe of protocol 1.1)."""
    with socket.create_connection((bench.host, bench.port), timeout=2.0) as sock:
        reader = sock.makefile("rb")
        while not stop.is_set():
            n = robot.link.seq + 1
            for line in (P.encode(n, P.HOME, session=robot.link.session),
                         P.encode(n, P.MOVE, "+2.0000", "+0.0000", "+0.0000", session=robot.link.session)):
                sock.sendall(line)
                replies.append(P.decode(reader.readline()))


def test_a_token_thief_on_another_connection_changes_no_row_of_a_collect():
    import threading

    from tendonlab.control.collect import run_actions
    from tendonlab.kinematics import ConstantCurvature

    actions = np.array([[a, b, 0.0] for a in (0.0, 1.5, 3.0) for b in (0.0, 2.0, 4.0)])
    with VirtualBench("cc", speed=100.0, natnet=False) as bench, BenchRobot(bench.url, **FAST) as robot:
        stop, replies = threading.Event(), []
        thief = threading.Thread(target=_intrude, args=(bench, robot, stop, replies), daemon=True)
        robot.measure = lambda frames=None: bench.robot.true_tip()  # the pose the PLC is in, exactly
        thief.start()
        try:
            tips = run_actions(robot, actions)
        finally:
            stop.set()
            thief.join(5)
    assert len(replies) > 20 and {(r.verb, r.fields) for r in replies} == {("ERR", ("SESSION", "HELD"))}
    np.testing.assert_allclose(tips, ConstantCurvature().forward(actions), atol=1e-3)  # every row right
    executed = [(e.verb, e.position) for e in bench.plc.log]
    assert executed == [x for a in actions for x in (("HOME", (0.0, 0.0, 0.0)), ("MOVE", tuple(a)))]


def test_a_frozen_program_releases_the_bench_after_the_lease_and_learns_it_was_moved():
    import time

    with VirtualBench("cc", speed=None, natnet=False, lease=60.0) as bench:
        frozen = BenchRobot(bench.url, **FAST)
        frozen.connect()
        frozen.move([1.0, 0.0, 0.0])
        with pytest.raises(PLCError, match="another program controls this bench"):
            BenchRobot(bench.url, **FAST).connect()  # held: the frozen program's connection is open
        bench.plc.lease = 0.2
        time.sleep(0.3)  # frozen (SIGSTOP): no FIN, nothing sent, for longer than the lease
        with BenchRobot(bench.url, **FAST) as other:
            other.home()
        # Thawed, the first program's next command finds its session gone and the bench moved.
        with pytest.raises(BenchError, match="another program commanded the bench meanwhile"):
            frozen.move([2.0, 0.0, 0.0])
        frozen.close()
        assert bench.plc.stats.leases_expired >= 1
        np.testing.assert_allclose(bench.plc.position_mm, [0.0, 0.0, 0.0])  # the thawed move never ran


def test_a_program_silent_since_it_attached_resumes_after_another_program_s_earlier_commands():
    """Found in CI: a follow that computed for longer than the lease before its first move was
    refused, because the PLC's last command (the collect's, before it attached) was not its own."""
    import time

    with VirtualBench("cc", speed=None, natnet=False, lease=60.0) as bench:
        with BenchRobot(bench.url, **FAST) as collect:
            collect.move([2.0, 0.0, 0.0])
        with BenchRobot(bench.url, **FAST) as follow:  # attached: the PLC's last command is the collect's
            bench.plc.lease = 0.2
            time.sleep(0.35)  # computing before its first move, silent for longer than the lease
            follow.move([1.0, 1.0, 0.0])
            assert follow.link.stats.lapsed_sessions == 1
        np.testing.assert_allclose(bench.plc.position_mm, [1.0, 1.0, 0.0])


def test_a_session_that_lapsed_untouched_is_resumed_and_the_move_goes_on():
    import time

    with VirtualBench("cc", speed=None, natnet=False, lease=0.2) as bench, BenchRobot(bench.url, **FAST) as robot:
        robot.move([1.0, 0.0, 0.0])
        time.sleep(0.35)  # an idle program: the PLC releases its session, nobody takes it
        robot.move([2.0, 0.5, 0.0])
        assert robot.link.stats.lapsed_sessions >= 1
        np.testing.assert_allclose(bench.plc.position_mm, [2.0, 0.5, 0.0])
    assert bench.plc.stats.leases_expired == robot.link.stats.lapsed_sessions


def test_the_accept_loop_survives_running_out_of_file_descriptors():
    """The probe: after one EMFILE (a flood of clients) the virtual bench accepted no connection again."""
    import errno

    class Exhausted:
        """The listening socket of a process out of descriptors: its next accepts fail with EMFILE."""

        def __init__(self, listener, failures: int) -> None:
            self.listener, self.failures = listener, failures

        def accept(self):
            if self.failures:
                self.failures -= 1
                raise OSError(errno.EMFILE, "Too many open files")
            return self.listener.accept()

        def __getattr__(self, name):
            return getattr(self.listener, name)

    with VirtualBench("cc", speed=None, natnet=False) as bench:
        bench._listener = Exhausted(bench._listener, failures=5)
        with BenchRobot(bench.url, **FAST) as robot:  # served once descriptors are free again
            robot.move([1.0, 0.0, 0.0])
        assert bench.accept_errors == 5
        np.testing.assert_allclose(bench.plc.position_mm, [1.0, 0.0, 0.0])

"""The line protocol (framing, checksums, resynchronisation) and the PLC's logic, without I/O."""

from __future__ import annotations

import numpy as np
import pytest

from tendonlab.bench import protocol as P
from tendonlab.robots import make_robot
from tendonlab.virtual.plc import VirtualPLC


def test_checksum_is_the_xor_of_the_body():
    # '1' ^ ',' ^ 'I' ^ 'D' = 0x31 ^ 0x2C ^ 0x49 ^ 0x44 = 0x10
    assert P.checksum("1,ID") == "10"
    assert P.encode(1, "ID") == b"$1,ID*10\n"


def test_encode_decode_round_trip():
    line = P.encode(17, P.MOVE, "+2.5000", "-0.3000", "+0.0000")
    msg = P.decode(line)
    assert (msg.seq, msg.verb, msg.fields) == (17, "MOVE", ("+2.5000", "-0.3000", "+0.0000"))
    assert P.decode(line.replace(b"\n", b"\r\n")) == msg


@pytest.mark.parametrize(
    "line, reason",
    [
        (b"1,ID*10\n", "does not start"),
        (b"$1,ID\n", "no '*'"),
        (b"$1,ID*11\n", "checksum"),
        (b"$x,ID*" + P.checksum("x,ID").encode() + b"\n", "not an integer"),
        (b"$1000000000000000000,ID*" + P.checksum("1000000000000000000,ID").encode() + b"\n", "outside"),
        (b"$5*" + P.checksum("5").encode() + b"\n", "verb"),
    ],
)
def test_decode_refuses_bad_lines(line, reason):
    with pytest.raises(P.ProtocolError, match=reason):
        P.decode(line)


def test_format_and_parse_mm_carry_the_direction():
    assert P.format_mm(2.5) == "+2.5000"
    assert P.format_mm(-0.3) == "-0.3000"
    assert P.format_mm(-0.00001) == "+0.0000"  # no negative zero on the wire
    assert P.parse_mm("-0.3000", "motor 1") == -0.3
    with pytest.raises(P.ProtocolError, match="direction sign"):
        P.parse_mm("2.5", "motor 2")
    with pytest.raises(P.ProtocolError, match="not a number"):
        P.parse_mm("+abc", "motor 2")


def test_line_reader_resynchronises_after_garbage_and_truncation():
    good1, good2 = P.encode(3, P.ACK), P.encode(3, P.DONE, "+1.0000", "+0.0000", "+0.0000")
    reader = P.LineReader()
    stream = b"\x00\xffnoise" + good1[:5] + good2  # garbage, then a line cut by the next '$'
    msgs = reader.feed(stream[:7]) + reader.feed(stream[7:])
    assert [m.verb for m in msgs] == ["DONE"]
    assert reader.garbage_bytes == 7
    assert reader.bad_lines == 1
    msgs = reader.feed(good1[:4]) + reader.feed(good1[4:])  # split across reads
    assert [m.verb for m in msgs] == ["ACK"]


def test_line_reader_drops_corrupt_and_overlong_lines():
    reader = P.LineReader(max_line=40)
    line = bytearray(P.encode(9, P.DONE, "+1.0000", "+0.0000", "+0.0000"))
    line[6] ^= 0x01
    assert reader.feed(bytes(line)) == []
    assert reader.feed(b"$" + b"1" * 60 + b"\n") == []
    assert reader.bad_lines == 2
    assert [m.seq for m in reader.feed(P.encode(10, P.ACK))] == [10]


# ------------------------------------------------------------------------------ the PLC
S = "A1B2C3D4"  # the session the tests' PC opened


def cmd(seq: int, verb: str, *fields) -> bytes:
    """A command line of session S."""
    return P.encode(seq, verb, *fields, session=S)


def plc(**kw) -> VirtualPLC:
    kw.setdefault("lease", None)  # these tests jump the clock; the lease has its own tests
    p = VirtualPLC(make_robot("cc"), **kw)
    assert [r.verb for r in send(p, cmd(1000, P.OPEN))] == ["OPEN"]
    return p


def send(p: VirtualPLC, line: bytes, now: float = 0.0) -> list[P.Message]:
    return [P.decode(r) for r in p.handle(P.decode(line), now)]


def test_move_is_relative_travel_converted_to_steps():
    p = plc(speed=None, steps_per_rev=3200)  # 8 mm / 3200 steps = 2.5 um per step
    replies = send(p, cmd(1, P.MOVE, "+2.5000", "+0.0000", "+1.0010"))
    assert [r.verb for r in replies] == ["ACK", "DONE"]
    assert p.steps.tolist() == [1000, 0, 400]  # 1.001 mm -> 400.4 steps -> 400
    assert replies[1].fields == ("+2.5000", "+0.0000", "+1.0000")
    replies = send(p, cmd(2, P.MOVE, "-1.0000", "+0.5000", "+0.0000"))
    assert replies[1].fields == ("+1.5000", "+0.5000", "+1.0000")
    np.testing.assert_allclose(p.robot.position, [1.5, 0.5, 1.0])


def test_motion_takes_travel_over_speed():
    p = plc(speed=4.0)
    assert [r.verb for r in send(p, cmd(1, P.MOVE, "+2.0000", "+1.0000", "+0.0000"), now=10.0)] == ["ACK"]
    assert p.next_event() == pytest.approx(10.5)  # 2 mm at 4 mm/s
    assert p.poll(10.49) == []
    done = [P.decode(r) for r in p.poll(10.5)]
    assert [d.verb for d in done] == ["DONE"] and p.state == "IDLE"


def test_a_retry_is_never_executed_twice():
    p = plc(speed=1.0)
    line = cmd(5, P.MOVE, "+1.0000", "+0.0000", "+0.0000")
    send(p, line, now=0.0)
    assert [r.verb for r in send(p, line, now=0.5)] == ["ACK"]  # still moving: ACK again
    final = [P.decode(r) for r in p.poll(1.0)]
    again = send(p, line, now=2.0)  # done: the stored DONE, nothing moves
    assert again == final
    assert p.stats.executed_moves == 1 and p.stats.duplicates == 2
    assert p.steps.tolist() == [400, 0, 0]


def test_same_number_other_command_is_refused():
    p = plc(speed=None)
    send(p, cmd(5, P.MOVE, "+1.0000", "+0.0000", "+0.0000"))
    (reply,) = send(p, cmd(5, P.MOVE, "+2.0000", "+0.0000", "+0.0000"))
    assert (reply.verb, reply.fields[0]) == ("ERR", "SEQ")
    assert p.steps.tolist() == [400, 0, 0]


def test_busy_range_unknown_malformed():
    p = plc(speed=1.0)
    send(p, cmd(1, P.MOVE, "+1.0000", "+0.0000", "+0.0000"))
    (busy,) = send(p, cmd(2, P.HOME), now=0.1)
    assert busy.fields[:2] == ("BUSY", "1")
    p.poll(5.0)
    (rng,) = send(p, cmd(3, P.MOVE, "+9.5000", "+0.0000", "+0.0000"))
    assert rng.fields == ("RANGE", "1", "+10.5000", "10")
    assert [r.fields[0] for r in send(p, cmd(4, "JUMP"))] == ["UNKNOWN"]
    assert [r.fields[0] for r in send(p, cmd(5, P.MOVE, "1.0", "+0", "+0"))] == ["MALFORMED"]
    (short,) = send(p, cmd(6, P.MOVE, "+1.0000"))
    assert short.fields == ("MALFORMED", "MOVE needs 3 travels; got 1")  # no ',' inside a field
    assert p.steps.tolist() == [400, 0, 0]  # none of them moved anything


def test_limit_switch_stops_all_motors_and_faults_until_home():
    p = plc(speed=None, switch_mm=6.0)
    replies = send(p, cmd(1, P.MOVE, "+8.0000", "+4.0000", "+0.0000"))
    assert [r.verb for r in replies] == ["ACK", "ERR"]
    assert replies[1].fields == ("LIMIT", "1", "+6.0000")
    assert p.state == "FAULT"
    np.testing.assert_allclose(p.position_mm, [6.0, 4.0, 0.0])  # motor 2 arrived before the trip
    (fault,) = send(p, cmd(2, P.MOVE, "-1.0000", "+0.0000", "+0.0000"))
    assert fault.fields[0] == "FAULT"
    (stat,) = send(p, cmd(3, P.STATUS))  # a refused command does not become the last one
    assert stat.fields[:2] == ("FAULT", "1") and stat.fields[-2:] == ("100", "SELF")
    replies = send(p, cmd(4, P.HOME))
    assert replies[1].verb == "DONE" and p.state == "IDLE"
    assert p.steps.tolist() == [0, 0, 0]


def test_identify_and_status():
    p = plc(speed=None, lease=5.0)
    (ident,) = send(p, cmd(1, P.ID))
    assert ident.fields == (VirtualPLC.name, P.PROTOCOL_VERSION, "3", "8", "3200", "10", "instant", "5")
    (stat,) = send(p, cmd(2, P.STATUS))
    assert stat.fields == ("IDLE", "0", "+0.0000", "+0.0000", "+0.0000", "000", "NONE")


def test_released_runner_leaves_the_cable_slack():
    p = plc(speed=None)
    send(p, cmd(1, P.MOVE, "-2.0000", "+3.0000", "+0.0000"))
    np.testing.assert_allclose(p.position_mm, [-2.0, 3.0, 0.0])
    np.testing.assert_allclose(p.robot.position, [0.0, 3.0, 0.0])


def test_the_protocol_documents_examples_are_what_the_plc_does():
    """Replay every example session of docs/bench-protocol.md against the virtual PLC."""
    import re
    from pathlib import Path

    doc = (Path(__file__).resolve().parents[1] / "docs" / "bench-protocol.md").read_text()
    section = doc[doc.index("## 7. Example sessions") : doc.index("## 8.")]
    blocks = re.findall(r"```\n(.*?)```", section, flags=re.S)
    assert len(blocks) == 4
    for block, switch in zip(blocks, (None, 6.0, None, None)):
        p = VirtualPLC(make_robot("cc"), speed=5.0, switch_mm=switch)
        now, produced, documented = 0.0, [], []
        for line in block.splitlines():
            who, _, rest = line.strip().partition(":")
            text = rest.strip().split("  ")[0]
            if who == "PLC":
                documented.append(text)
            elif who in ("PC", "PC2", "PC3"):
                P.decode(text)  # every documented command is a valid line
                if "flipped" in rest:
                    produced.append(p.bad_line("checksum").decode().strip())
                    continue
                channel = who  # each program on its own connection
                produced += [r.decode().strip() for r in p.handle(P.decode(text), now, channel)]
                # Let a motion end (the longest: 8 mm at 5 mm/s); the sessions' 5 s lease never lapses here.
                now += 2.0 if P.decode(text).verb in (P.MOVE, P.HOME) else 0.1
                produced += [r.decode().strip() for r in p.poll(now, channel)]
        it = iter(produced)
        assert all(any(d == q for q in it) for d in documented), (documented, produced)
        assert len(produced) - len(documented) <= 1  # at most the line the session says is lost

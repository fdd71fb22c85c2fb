"""The bench over Modbus: the register map, the driver against the real pymodbus server of the
virtual bench (TCP on loopback and RTU over a pty), every fault kind survived or reported, and
no command ever executed twice."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

pytest.importorskip("pymodbus")

from pymodbus.client import ModbusTcpClient  # noqa: E402

from tendonlab.bench import modbus_map as M  # noqa: E402
from tendonlab.bench.link import BenchError, PLCError  # noqa: E402
from tendonlab.cli import main  # noqa: E402
from tendonlab.errors import SpecError  # noqa: E402
from tendonlab.rails import RailError  # noqa: E402
from tendonlab.robots import make_robot  # noqa: E402
from tendonlab.robots.bench import ModbusBenchRobot  # noqa: E402
from tendonlab.virtual.modbus_bench import MODBUS_FAULT_KINDS, ModbusBench  # noqa: E402

FAST = dict(ack_timeout=0.1, done_margin=0.2, retries=8, reconnect_timeout=3.0)


def executed_seqs(bench) -> list[int]:
    return [entry.seq for entry in bench.plc.log]


# --------------------------------------------------------------------------- the register map
def test_reference_map_round_trips_and_word_orders(tmp_path):
    m = M.RegisterMap.load()
    assert (m.command.start, m.command.count, m.status.start, m.status.count) == (0, 9, 100, 13)
    regs = m.encode_command([2000, -5, 10000], M.MOVE, seq=65535, owner=4242)
    assert regs[:2] == [0, 2000] and regs[2:4] == [0xFFFF, 0xFFFB]  # high word first, two's complement
    assert m.decode_command(regs) == ((2000, -5, 10000), M.MOVE, 65535, 4242)
    text = M.reference_map_path().read_text().replace('word_order = "high-first"', 'word_order = "low-first"')
    (tmp_path / "cdab.toml").write_text(text)
    low = M.RegisterMap.load(tmp_path / "cdab.toml")
    assert low.encode_command([2000, 0, 0], M.MOVE, 1)[:2] == [2000, 0]
    status = M.ModbusStatus(M.DONE, 7, 0, 0, 65535, 0b101, (1, -2, 3), 4242)
    assert low.decode_status(low.encode_status(status)) == status


@pytest.mark.parametrize(
    "edit, message",
    [
        (("seq = 7", "seq = 8"), r"\[command\] has a gap at addresses 7..7"),
        (("seq = 7", "seq = 6"), r"\[command\] fields 'command' and 'seq' overlap at address 6"),
        (("target_um = 0 ", "target_um = 96 ", "command = 6 ", "command = 102 ", "seq = 7 ", "seq = 103 ", "owner = 8 ", "owner = 104 "),
         r"blocks \[command\] and \[status\] overlap at address 100"),
        (("heartbeat = 104", "heartbat = 104"), r"\[status\] has unknown field\(s\) \['heartbat'\]"),
        (('word_order = "high-first"', 'word_order = "middle"'), r"word_order = 'middle': must be one of"),
        (("version = 2\n", "version = 1\n"), r"version = 1: this tendonlab reads map version 2"),
    ],
)
def test_bad_maps_are_refused_naming_the_field(tmp_path, edit, message):
    path = tmp_path / "map.toml"
    text = M.reference_map_path().read_text()
    for old, new in zip(edit[::2], edit[1::2]):
        text = text.replace(old, new, 1)
    path.write_text(text)
    with pytest.raises(M.MapError, match=message):
        M.RegisterMap.load(path)


def test_map_option_only_for_modbus_and_unknown_url_options_refused(tmp_path):
    with pytest.raises(SpecError, match=r"option\(s\) \['map'\] apply to Modbus PLCs only"):
        make_robot(f"bench:socket://127.0.0.1:1?map={tmp_path / 'm.toml'}")
    with pytest.raises(ValueError, match=r"unknown option\(s\) 'colour=red' for a Modbus PLC"):
        make_robot("bench:modbus-tcp://127.0.0.1:1?colour=red")
    with pytest.raises(M.MapError, match="cannot be read"):
        make_robot(f"bench:modbus-tcp://127.0.0.1:1?map={tmp_path / 'missing.toml'}")


# --------------------------------------------------------------------------- round trips
@pytest.mark.parametrize("transport", ["modbus-tcp", "modbus-rtu"])
def test_move_home_readback_and_limit_switch(transport):
    with ModbusBench("cc", transport=transport, speed=None, natnet=False, switch_mm=8.0) as bench:
        robot = make_robot(f"bench:{bench.url}?ack_timeout=0.3")
        assert isinstance(robot, ModbusBenchRobot)
        with robot:
            assert robot.identity.motors == 3 and robot.identity.range_mm == 10.0
            robot.home()
            robot.move([2.0, 0.5, 0.0])
            np.testing.assert_allclose(bench.plc.position_mm, [2.0, 0.5, 0.0])
            status = robot.link.status()
            assert status["state"] == "DONE" and status["position_mm"] == [2.0, 0.5, 0.0]
            with pytest.raises(PLCError, match="limit switch hit on motor 3 at \\+8.0000 mm") as info:
                robot.move([0.0, 0.0, 9.0])
            assert info.value.code == "LIMIT" and robot.link.status()["switches"] == "001"
            with pytest.raises(PLCError, match="in FAULT"):
                robot.move([1.0, 0.0, 0.0])  # refused: only HOME or RESET
            robot.home()  # clears the FAULT
            robot.move([1.0, 0.0, 0.0])
        assert [e.verb for e in bench.plc.log] == ["HOME", "MOVE", "MOVE", "HOME", "MOVE"]
        assert len(set(executed_seqs(bench))) == 5


def test_motion_timing_and_a_restarted_pc_continues_numbering():
    with ModbusBench("cc", speed=20.0, natnet=False) as bench:
        with ModbusBenchRobot(bench.url, ack_timeout=0.2) as robot:
            robot.move([4.0, 0.0, 0.0])  # 0.2 s at 20 mm/s: polled until DONE
            last = robot.link.seq
        with ModbusBenchRobot(bench.url, ack_timeout=0.2) as robot:
            assert robot.link.seq == last + 1  # read back from the PLC (the close's RELEASE): the next number is new
            np.testing.assert_allclose(robot._plc_pos, [4.0, 0.0, 0.0])
            robot.home()
        assert executed_seqs(bench) == [last, last + 2]


def test_a_rewritten_command_block_is_executed_once():
    with ModbusBench("cc", speed=None, natnet=False) as bench:
        m = bench.register_map
        client = ModbusTcpClient("127.0.0.1", port=bench.port, timeout=1.0)
        assert client.connect()
        block = m.encode_command([3000, 0, 0], M.MOVE, seq=5, owner=77)
        for _ in range(3):  # a retry after a lost response writes the very same block
            assert not client.write_registers(m.command.start, block, device_id=1).isError()
        status = m.decode_status(client.read_holding_registers(m.status.start, count=m.status.count, device_id=1).registers)
        assert (status.state, status.state_seq, status.position_um) == (M.DONE, 5, (3000, 0, 0))
        old = m.encode_command([6000, 0, 0], M.MOVE, seq=4, owner=77)  # behind the last number: a delayed old write
        assert not client.write_registers(m.command.start, old, device_id=1).isError()
        client.close()
        assert executed_seqs(bench) == [5]
        assert bench.plc.stats.repeats == 2 and bench.plc.stats.old == 1


def test_rails_and_range_are_refused_before_any_write():
    with ModbusBench("cc", speed=None, natnet=False) as bench:
        with ModbusBenchRobot(bench.url) as robot:
            writes = bench.plc.stats.writes
            with pytest.raises(RailError, match="cable 2: 10.5 mm is above the rail maximum 10 mm"):
                robot.move([0.0, 10.5, 0.0])
            with pytest.raises(BenchError, match="motor 1: target \\+12.0000 mm is outside the PLC's range \\+-10 mm; nothing was sent"):
                robot.link.execute(M.MOVE, [12.0, 0.0, 0.0])
            assert bench.plc.stats.writes == writes == 0


# --------------------------------------------------------------------------- STOP and RESET
def test_stop_halts_a_move_in_progress():
    """A STOP through the driver while a MOVE runs (from another PC): the runners stop between
    start and target at once, the PLC is IDLE naming the STOP, the MOVE never reports DONE and
    its driver reports it as stopped from elsewhere."""
    with ModbusBench("cc", speed=2.0, natnet=False) as bench:
        with ModbusBenchRobot(bench.url, **FAST) as mover:
            outcome = []

            def move():
                try:
                    mover.move([8.0, 4.0, 0.0])  # 4 s at 2 mm/s
                    outcome.append("returned")
                except PLCError as exc:
                    outcome.append(exc)

            thread = threading.Thread(target=move)
            thread.start()
            deadline = time.monotonic() + 5.0
            while bench.plc.state != M.BUSY and time.monotonic() < deadline:
                time.sleep(0.005)
            time.sleep(0.3)
            with ModbusBenchRobot(bench.url, **FAST) as operator:  # attached while BUSY: numbers after the MOVE
                move_seq = bench.plc.state_seq
                stopped = operator.link.execute(M.STOP)
                stop_seq = operator.link.seq
                thread.join(10.0)
                status = operator.link.status()
                time.sleep(0.3)  # nothing moves after a STOP
                later = operator.link.status()
        assert stop_seq != move_seq and (status["state"], status["last_seq"], status["error"]) == ("IDLE", stop_seq, "NONE")
        assert 0.2 < stopped[0] < 8.0 and 0.2 < stopped[1] < 4.0 and stopped[2] == 0.0  # between start and target
        assert status["position_mm"] == later["position_mm"] == stopped.tolist()
        np.testing.assert_allclose(bench.plc.position_mm, stopped, atol=1e-3)  # read back in whole µm
        assert [(e.seq, e.verb, e.ok) for e in bench.plc.log] == [(move_seq, "MOVE", False)]  # no DONE for it
        assert bench.plc.stats.executed == {"MOVE": 1, "STOP": 1, "RELEASE": 1}  # a STOP is obeyed from any program
        assert len(outcome) == 1 and isinstance(outcome[0], PLCError) and outcome[0].code == "SUPERSEDED"
        assert f"MOVE seq {move_seq}" in str(outcome[0]) and f"later command (seq {stop_seq}, state IDLE)" in str(outcome[0])


def test_reset_clears_a_fault_so_that_move_and_home_are_accepted_again():
    """A limit switch puts the PLC in FAULT; a MOVE is then refused (error FAULT, the PLC stays in
    FAULT, nothing moves); RESET clears it without moving, and MOVE and HOME run again."""
    with ModbusBench("cc", speed=None, natnet=False, switch_mm=8.0) as bench:
        with ModbusBenchRobot(bench.url, ack_timeout=0.3) as robot:
            robot.home()
            with pytest.raises(PLCError, match="limit switch hit on motor 3") as info:
                robot.move([0.0, 0.0, 9.0])  # the injected fault: the switch at 8 mm
            assert info.value.code == "LIMIT" and robot.link.status()["state"] == "FAULT"
            with pytest.raises(PLCError, match=r"the PLC is in FAULT \(a limit switch tripped earlier\) and refused the MOVE; "
                                                r"send the robot home \(HOME\) or clear the fault \(RESET\)") as info:
                robot.move([1.0, 0.0, 0.0])
            assert info.value.code == "FAULT"
            status = robot.link.status()
            assert (status["state"], status["error"], status["position_mm"]) == ("FAULT", "FAULT", [0.0, 0.0, 8.0])
            at = robot.link.execute(M.RESET)
            status = robot.link.status()
            assert (status["state"], status["error"], status["last_seq"]) == ("IDLE", "NONE", robot.link.seq)
            assert at.tolist() == status["position_mm"] == [0.0, 0.0, 8.0]  # RESET moves nothing
            robot.move([1.0, 0.0, 2.0])  # accepted again
            assert robot.link.status()["state"] == "DONE"
            np.testing.assert_allclose(bench.plc.position_mm, [1.0, 0.0, 2.0])
            with pytest.raises(PLCError, match="limit switch hit on motor 1"):
                robot.move([9.5, 0.0, 0.0])
            robot.link.execute(M.RESET)
            robot.home()  # and HOME after a RESET
            assert robot.link.status()["state"] == "DONE" and bench.plc.position_mm.tolist() == [0.0, 0.0, 0.0]
        assert [(e.verb, e.ok) for e in bench.plc.log] == [("HOME", True), ("MOVE", False), ("MOVE", True), ("MOVE", False), ("HOME", True)]
        assert bench.plc.stats.executed["RESET"] == 2 and bench.plc.stats.errors == {"LIMIT": 2, "FAULT": 1}


# --------------------------------------------------------------------------- faults
@pytest.mark.parametrize("kind", MODBUS_FAULT_KINDS)
def test_each_fault_kind_is_survived_without_a_double_execution(kind):
    moves = 15
    with ModbusBench("cc", speed=None, natnet=False, fault_rate=0.25, faults=[kind], disconnect_s=0.2, freeze_s=0.2, seed=3) as bench:
        with ModbusBenchRobot(bench.url, heartbeat_timeout=0.6, **FAST) as robot:
            rng = np.random.default_rng(0)
            for _ in range(moves):
                robot.home()
                d = np.round(rng.uniform(0, 10, 3), 2)
                robot.move(d)
                np.testing.assert_allclose(bench.plc.position_mm, d, atol=2e-3)
            stats = robot.link.stats
        assert bench.fault_stats.injected.get(kind, 0) >= 3
        seqs = executed_seqs(bench)
        assert len(seqs) == len(set(seqs)) == 2 * moves, "a command was executed twice"
    if kind == "timeout":
        assert stats.timeouts >= 3
    elif kind == "exception":
        assert stats.exceptions >= 3
    elif kind == "disconnect":
        assert stats.reconnects >= 1


def test_a_lost_write_response_is_rewritten_and_not_executed_again():
    with ModbusBench("cc", speed=None, natnet=False) as bench:
        with ModbusBenchRobot(bench.url, **FAST) as robot:
            script = iter(["timeout"] * 4)  # the next requests' responses (or the requests) are lost
            bench._draw = lambda read: next(script, None)
            robot.move([1.0, 2.0, 3.0])
            assert robot.link.stats.timeouts == 4 and robot.link.stats.resends >= 4
            moved = robot.link.seq
        assert executed_seqs(bench) == [moved]


def test_a_frozen_heartbeat_is_reported_with_its_seconds_and_limit():
    with ModbusBench("cc", speed=None, natnet=False, freeze_s=5.0) as bench:
        with ModbusBenchRobot(bench.url, heartbeat_timeout=0.25, poll_s=0.01) as robot:
            robot.move([1.0, 0.0, 0.0])
            bench._draw = lambda read: "heartbeat" if read else None
            robot.link.read_status()  # the counter freezes here
            bench._draw = lambda read: None
            with pytest.raises(BenchError, match=r"heartbeat \(register 104\) has not changed for 0\.[2-9]\d s \(limit 0.25 s"):
                for _ in range(100):
                    robot.link.read_status()
                    __import__("time").sleep(0.02)


def test_a_stale_status_block_is_waited_out():
    with ModbusBench("cc", speed=None, natnet=False) as bench:
        with ModbusBenchRobot(bench.url, **FAST) as robot:
            script = iter([None, None, "stale", "stale"])  # the owner check, the write, then two reads that show the old status
            bench._draw = lambda read: next(script, None)
            robot.move([2.0, 0.0, 0.0])
            assert robot.link.stats.stale_status == 2
        assert len(executed_seqs(bench)) == 1


def test_a_map_that_does_not_match_the_plc_is_a_clear_error(tmp_path):
    path = tmp_path / "shifted.toml"
    text = M.reference_map_path().read_text()
    for old, new in (("version = 200", "version = 300"), ("motors = 201", "motors = 301"), ("um_per_rev = 202", "um_per_rev = 302"),
                     ("steps_per_rev = 204", "steps_per_rev = 304"), ("range_um = 205", "range_um = 305"),
                     ("speed_um_s = 207", "speed_um_s = 307"), ("heartbeat_ms = 209", "heartbeat_ms = 309"),
                     ("lease_ms = 210", "lease_ms = 310")):
        text = text.replace(old, new)
    path.write_text(text)
    with ModbusBench("cc", speed=None, natnet=False) as bench:
        with pytest.raises(BenchError, match=r"exception response 02 \(illegal data address\).*does not implement the register map"):
            make_robot(f"bench:{bench.url}?map={path}").connect()


# --------------------------------------------------------------------------- the CLI
def test_cli_serve_modbus_tcp_and_collect_end_to_end(tmp_path):
    import json
    import signal
    import subprocess
    import sys
    import time

    from tendonlab.data import read_dataset
    from tendonlab.kinematics.grid import action_grid

    def cli(*args):
        return subprocess.Popen([sys.executable, "-m", "tendonlab", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)

    ready = tmp_path / "ready.json"
    server = cli("bench", "serve", "--modbus-tcp", "127.0.0.1:0", "--natnet-port", "0", "--speed", "instant",
                 "--fault-rate", "0.03", "--frame-rate", "400", "--seed", "4", "--ready-file", str(ready), "--json")
    try:
        deadline = time.monotonic() + 20
        while not ready.exists():
            assert time.monotonic() < deadline and server.poll() is None, "the server did not start"
            time.sleep(0.05)
        info = json.loads(ready.read_text())
        assert info["url"].startswith("modbus-tcp://127.0.0.1:")
        out = tmp_path / "bench.parquet"
        collect = cli("collect", "--robot", f"bench:{info['url']}?ack_timeout=0.1&done_margin=0.2&retries=8",
                      "--tracker", info["natnet"], "--out", str(out), "--step", "2.5", "--no-progress")
        stdout, stderr = collect.communicate(timeout=120)
        assert collect.returncode == 0, stderr
        assert "wrote 61 rows" in stdout
    finally:
        server.send_signal(signal.SIGTERM)
        server_out, _ = server.communicate(timeout=20)
    stats = json.loads(server_out.strip().splitlines()[-1])["stats"]
    np.testing.assert_allclose(read_dataset(out).actions, action_grid(3, 2.5, 10.0))
    assert stats["commands_executed"] == {"HOME": 62, "MOVE": 61, "RELEASE": 1} and stats["faults_total"] > 0


@pytest.mark.parametrize(
    "args, message",
    [
        (["--modbus-rtu"], "--modbus-rtu: the virtual bench serves Modbus RTU on a pseudo-terminal; add --pty"),
        (["--modbus-tcp", "--pty"], "--modbus-tcp serves TCP; for a pseudo-terminal use --modbus-rtu --pty"),
        (["--modbus-tcp", "localhost"], "--modbus-tcp 'localhost': expected HOST:PORT"),
        (["--map", "m.toml"], "--map applies to a Modbus bench only"),
        (["--modbus-tcp", "--faults", "garbage"], "faults ['garbage']: choose from timeout, exception, disconnect, stale, heartbeat"),
    ],
)
def test_cli_serve_refuses_bad_modbus_options(args, message, capsys):
    from tendonlab.cli import main

    assert main(["bench", "serve", *args, "--duration", "0", "--no-natnet"]) == 2
    assert message in capsys.readouterr().err


# ------------------------------------------------------------------------- one owner at a time
def test_another_program_s_writes_are_refused_while_one_owns_the_bench_and_bench_home_names_the_owner(capsys):
    with ModbusBench("cc", speed=None, natnet=False) as bench:
        m = bench.register_map
        with ModbusBenchRobot(bench.url, **FAST) as robot:
            robot.move([2.0, 0.0, 0.0])
            owner = robot.link.owner
            # A raw client: without an owner id, and with another one: exception 03, nothing stored.
            client = ModbusTcpClient("127.0.0.1", port=bench.port, timeout=1.0)
            assert client.connect()
            for writer in (0, owner % 65535 + 1):
                reply = client.write_registers(m.command.start, m.encode_command([0, 0, 0], M.HOME, seq=999, owner=writer), device_id=1)
                assert reply.isError() and reply.exception_code == 3, writer
            part = client.write_registers(m.command.start, [0, 0], device_id=1)  # part of the block: refused too
            assert part.isError() and part.exception_code == 2
            client.close()
            # `tendonlab bench home` from a second terminal is refused, naming the owner.
            assert main(["bench", "home", "--robot", f"bench:{bench.url}?owner_wait=0.3"]) != 0
            err = capsys.readouterr().err
            assert f"another program owns this bench (owner id {owner}" in err and "stop it first" in err
            robot.move([3.0, 0.0, 0.0])  # undisturbed
            np.testing.assert_allclose(bench.plc.position_mm, [3.0, 0.0, 0.0])
        # Closing gave the bench back (RELEASE): another program may drive it at once.
        assert bench.plc.owner == 0
        assert main(["bench", "home", "--robot", f"bench:{bench.url}"]) == 0
        np.testing.assert_allclose(bench.plc.position_mm, [0.0, 0.0, 0.0])
        assert bench.plc.stats.refused == 3 and [e.verb for e in bench.plc.log].count("MOVE") == 2


def test_the_owner_lease_lapses_after_silence_never_during_a_motion():
    from tendonlab.virtual.modbus_plc import ModbusPLC, WriteRefused

    plc = ModbusPLC(make_robot("cc"), speed=1.0, lease=2.0)
    m = plc.map
    plc.write(m.command.start, m.encode_command([5000, 0, 0], M.MOVE, seq=1, owner=7), now=0.0)  # 5 s of motion
    for now in (4.0, 6.9):  # the lease counts from the motion's end (5 s)
        with pytest.raises(WriteRefused, match="program 7 owns the bench"):
            plc.write(m.command.start, m.encode_command([0, 0, 0], M.HOME, seq=2, owner=9), now=now)
    assert m.decode_status(plc.registers(m.status.start, m.status.count, now=7.1)).owner == 0  # lapsed
    plc.write(m.command.start, m.encode_command([0, 0, 0], M.HOME, seq=2, owner=9), now=7.2)
    assert plc.owner == 9 and plc.stats.leases_expired == 1 and plc.stats.refused == 2
    with pytest.raises(ValueError, match="lease must be > 0 s"):
        ModbusPLC(make_robot("cc"), lease=-1.0)


def test_a_lapsed_owner_goes_on_untouched_but_stops_when_another_program_moved_the_bench():
    import time

    with ModbusBench("cc", speed=None, natnet=False, lease=60.0) as bench:
        with ModbusBenchRobot(bench.url, **FAST) as robot:
            robot.move([1.0, 0.0, 0.0])
            bench.plc.lease = 0.1
            time.sleep(0.2)  # silent for longer than the lease: the bench is free, nobody took it
            robot.move([2.0, 0.0, 0.0])
            assert bench.plc.owner == robot.link.owner
            time.sleep(0.2)
            with ModbusBenchRobot(bench.url, **FAST) as other:  # the bench lapsed: another program homes it
                other.home()
            with pytest.raises(PLCError, match="another program commanded the bench meanwhile"):
                robot.move([3.0, 0.0, 0.0])
        np.testing.assert_allclose(bench.plc.position_mm, [0.0, 0.0, 0.0])


def test_a_client_that_homes_after_a_done_leaves_no_wrong_row():
    """The probe of map version 1: a second client wrote HOME (here with the owner id it read
    from the status block) after each DONE; the rows looked normal. Now the measurement is refused."""
    with ModbusBench("cc", speed=None, natnet=True) as bench:
        with ModbusBenchRobot(bench.url, tracker=bench.natnet_spec, **FAST) as robot:
            m = bench.register_map
            robot.move([2.0, 0.0, 0.0])
            robot.measure()  # nobody in between: kept
            client = ModbusTcpClient("127.0.0.1", port=bench.port, timeout=1.0)
            assert client.connect()
            status = m.decode_status(client.read_holding_registers(m.status.start, count=m.status.count, device_id=1).registers)
            forged = m.encode_command([0, 0, 0], M.HOME, seq=status.state_seq + 1, owner=status.owner)
            assert not client.write_registers(m.command.start, forged, device_id=1).isError()
            client.close()
            with pytest.raises(PLCError, match="the bench was commanded from elsewhere after this program's command"):
                robot.measure()

"""BenchRobot through the real serial code path (pyserial on a pty and on socket://) against
the virtual bench, and its NatNet tracker against the bench's NatNet stream."""

from __future__ import annotations

import time

import numpy as np
import pytest

from tendonlab.bench import protocol as P
from tendonlab.bench.link import BenchError, PLCError
from tendonlab.rails import RailError
from tendonlab.robots import make_robot
from tendonlab.robots.bench import BenchRobot
from tendonlab.virtual.bench import VirtualBench

FAST = dict(ack_timeout=0.2, done_margin=0.3, retries=6, reconnect_timeout=2.0)
TIP_TOL = 1.0  # mm: 0.1 mm noise per axis, 2 frames; a wrong pose is several mm away


@pytest.fixture(params=["tcp", "pty"])
def bench(request):
    with VirtualBench("sim:structure1", seed=3, speed=None, transport=request.param) as b:
        yield b


def test_spec_drives_the_bench_and_measures_through_natnet(bench):
    with make_robot(f"bench:{bench.url}", tracker=bench.natnet_spec, seed=0) as robot:
        assert isinstance(robot, BenchRobot) and robot.frame == "tracker"
        assert robot.identity.motors == 3 and robot.identity.mm_per_rev == 8.0
        robot.home()
        sent = robot.move([2.0, 0.0, 0.5])
        np.testing.assert_allclose(sent, [2.0, 0.0, 0.5])
        np.testing.assert_allclose(bench.plc.position_mm, [2.0, 0.0, 0.5])
        tip = robot.measure()
        assert np.linalg.norm(tip - bench.robot.true_tip()) < TIP_TOL
        markers = robot.measure_markers()
        assert markers.shape == (6, 3) and np.isfinite(markers).all()
        assert np.linalg.norm(markers[-1] - bench.robot.true_tip()) < TIP_TOL
        # Absolute commands become relative travel from the PLC's last position.
        robot.move([1.0, 3.0, 0.5])
        np.testing.assert_allclose(bench.plc.position_mm, [1.0, 3.0, 0.5])
        robot.home()
        np.testing.assert_allclose(bench.plc.position_mm, 0.0)
        meta = robot.describe()
        assert meta["plc"]["name"] == "tendonlab-virtual-plc" and meta["frame"] == "tracker"


def test_rails_are_checked_before_anything_is_sent(bench):
    with BenchRobot(bench.url, **FAST) as robot:
        before = bench.plc.stats.received
        with pytest.raises(RailError, match="cable 2: 12 mm is above the rail maximum 10 mm"):
            robot.move([0.0, 12.0, 0.0])
        with pytest.raises(RailError, match="not a finite"):
            robot.move([np.nan, 0.0, 0.0])
        assert bench.plc.stats.received == before


def test_relative_travel_on_the_wire():
    with VirtualBench("cc", speed=None, natnet=False) as bench, BenchRobot(bench.url, **FAST) as robot:
        seen = []
        original = bench.plc.handle
        bench.plc.handle = lambda msg, now, channel=None: (seen.append(msg), original(msg, now, channel))[1]
        robot.move([3.0, 0.0, 0.0])
        robot.move([1.0, 2.0, 0.0])
        assert [m.fields for m in seen if m.verb == "MOVE"] == [
            ("+3.0000", "+0.0000", "+0.0000"),
            ("-2.0000", "+2.0000", "+0.0000"),
        ]


def test_limit_switch_is_a_clear_error_and_home_recovers():
    with VirtualBench("cc", speed=None, switch_mm=6.0, natnet=False) as bench, BenchRobot(bench.url, **FAST) as robot:
        robot.home()
        with pytest.raises(PLCError, match="limit switch hit on motor 2 at \\+6.0000 mm") as info:
            robot.move([0.0, 8.0, 1.0])
        assert info.value.code == "LIMIT" and info.value.motor == 2
        assert "MOVE seq" in str(info.value) and "travel +0.0000,+8.0000,+1.0000" in str(info.value)
        with pytest.raises(PLCError, match="FAULT"):
            robot.move([1.0, 0.0, 0.0])
        robot.home()
        robot.move([1.0, 0.0, 0.0])
        np.testing.assert_allclose(bench.plc.position_mm, [1.0, 0.0, 0.0])


def test_out_of_range_and_unknown_commands_are_clear_errors():
    with VirtualBench("cc", speed=None, natnet=False) as bench, BenchRobot(bench.url, **FAST) as robot:
        with pytest.raises(PLCError, match="motor 3: target \\+10.5000 mm is outside the PLC's range") as info:
            robot.link.command(P.MOVE, "+0.0000", "+0.0000", "+10.5000")
        assert info.value.motor == 3
        with pytest.raises(PLCError, match="does not know this command"):
            robot.link.command("JUMP")


def test_plc_range_shorter_than_the_rails_is_refused_at_connect():
    with VirtualBench("cc", speed=None, range_mm=8.0, natnet=False) as bench:
        with pytest.raises(BenchError, match="range \\+-8 mm is shorter than the rail 10 mm"):
            BenchRobot(bench.url, **FAST).connect()


def test_realistic_motor_speed_is_waited_for():
    with VirtualBench("cc", speed=20.0, natnet=False) as bench, BenchRobot(bench.url, ack_timeout=1.0, done_margin=0.3) as robot:
        started = time.perf_counter()
        robot.move([10.0, 0.0, 0.0])  # 10 mm at 20 mm/s
        assert time.perf_counter() - started >= 0.5
        assert robot.link.stats.timeouts == 0  # the DONE wait accounts for the travel time


def test_a_plc_reporting_the_wrong_position_stops_the_run():
    with VirtualBench("cc", speed=None, natnet=False) as bench, BenchRobot(bench.url, **FAST) as robot:
        robot.move([1.0, 0.0, 0.0])
        bench.plc.steps[1] += 40  # the PLC's count slipped by 0.1 mm on motor 2
        with pytest.raises(BenchError, match="motor 2 is at \\+0.1000 mm, commanded \\+0.0000 mm"):
            robot.move([2.0, 0.0, 0.0])


def test_numbering_continues_after_the_plcs_last_command():
    with VirtualBench("cc", speed=None, natnet=False) as bench:
        with BenchRobot(bench.url, **FAST) as robot:
            robot.move([1.0, 0.0, 0.0])
            robot.home()
            last = robot.link.seq
        with BenchRobot(bench.url, **FAST) as robot:  # a restarted PC program
            assert robot.link.seq == last  # read from STATUS: the next MOVE is number last + 1
            robot.move([1.0, 0.0, 0.0])
            assert bench.plc.last_seq == last + 1
        assert bench.plc.stats.executed_moves == 2 and bench.plc.stats.duplicates == 0


def test_a_vanished_plc_is_a_clear_error():
    bench = VirtualBench("cc", speed=None, natnet=False).start()
    robot = BenchRobot(bench.url, ack_timeout=0.1, done_margin=0.1, retries=1, reconnect_timeout=0.3)
    robot.connect()
    bench.stop()
    with pytest.raises(BenchError, match="HOME seq .*(link lost|no valid final reply)"):
        robot.home()
    robot.close()


def test_bad_url_and_missing_tracker():
    with pytest.raises(BenchError, match="cannot open the serial link"):
        BenchRobot("/dev/does-not-exist-tty").connect()
    with VirtualBench("cc", speed=None, natnet=False) as bench, BenchRobot(bench.url, **FAST) as robot:
        with pytest.raises(BenchError, match="no tracker"):
            robot.measure()


def test_after_an_unknown_outcome_the_positions_are_read_back():
    with VirtualBench("cc", speed=None, natnet=False) as bench:
        with BenchRobot(bench.url, ack_timeout=0.05, done_margin=0.05, retries=1) as robot:
            robot.move([1.0, 0.0, 0.0])
            real = bench._draw_fault
            bench._draw_fault = lambda: "lost"  # the PLC executes, every reply is lost
            with pytest.raises(BenchError, match="no valid final reply"):
                robot.move([4.0, 2.0, 0.0])
            bench._draw_fault = real
            np.testing.assert_allclose(bench.plc.position_mm, [4.0, 2.0, 0.0])  # it did move
            robot.move([3.0, 0.0, 1.0])  # travel from where the PLC is, not from (1, 0, 0)
            np.testing.assert_allclose(bench.plc.position_mm, [3.0, 0.0, 1.0])


def test_marker_dropouts_on_the_stream_are_waited_out():
    with VirtualBench("sim:structure1", speed=None, dropout=0.4, seed=2, frame_rate=500.0) as bench:
        with BenchRobot(bench.url, tracker=bench.natnet_spec, **FAST) as robot:
            robot.move([0.0, 5.0, 0.0])
            tips = np.array([robot.measure() for _ in range(20)])
            markers = np.array([robot.measure_markers() for _ in range(20)])
        assert np.isfinite(tips).all()  # an occluded tip is never a number
        assert np.linalg.norm(tips - bench.robot.true_tip(), axis=1).max() < TIP_TOL
        assert 0.2 < np.isnan(markers[..., 0]).mean() < 0.6  # hidden markers are NaN rows


def test_two_programs_cannot_drive_one_serial_bench():
    with VirtualBench("cc", speed=None, transport="pty", natnet=False) as bench:
        with BenchRobot(bench.url, **FAST):
            with pytest.raises(BenchError, match="another program driving this bench"):
                BenchRobot(bench.url, **FAST).connect()


def test_the_stream_shows_the_robot_on_its_way():
    import threading

    with VirtualBench("sim:structure1", speed=10.0, seed=0, frame_rate=200.0) as bench:
        with BenchRobot(bench.url, tracker=bench.natnet_spec, ack_timeout=1.0) as robot:
            robot.home()
            start = bench.robot.true_tip()
            mover = threading.Thread(target=robot.move, args=([10.0, 0.0, 0.0],))
            mover.start()
            time.sleep(0.5)  # half way: 5 of 10 mm at 10 mm/s
            tip, _ = bench._frame()
            mover.join()
            end = bench.robot.true_tip()
    total = np.linalg.norm(end - start)
    assert total > 20
    assert 0.15 * total < np.linalg.norm(tip - start) < 0.85 * total

"""Trackers: the NatNet client on the ``natnet`` package against the virtual bench's NatNet
stream on loopback (freshness, occlusion, stale stream, units), and the simulated tracker."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from natnet import DataFrame, Version
from natnet.packet_buffer import PacketBuffer

from tendonlab.errors import SpecError
from tendonlab.robots import make_robot
from tendonlab.tracking import OccludedError, StaleFrameError, TrackerError, make_tracker
from tendonlab.tracking.natnet import NatNetTracker
from tendonlab.virtual.natnet_server import NatNetServer, frame_packet
from tendonlab.virtual.tracker import SimulatedTracker


class Source:
    """A frame source the test controls: the tip (mm, or None = occluded) and 6 markers."""

    def __init__(self) -> None:
        self.tip = np.array([1.0, 2.0, 110.0])
        self.markers = np.stack([np.zeros(6), np.zeros(6), np.linspace(18.3, 110, 6)], axis=1)
        self.lock = threading.Lock()

    def __call__(self):
        with self.lock:
            return (None if self.tip is None else self.tip.copy()), self.markers.copy()


@pytest.fixture
def stream():
    source = Source()
    server = NatNetServer(source, port=0, frame_rate=400.0).start()
    yield source, server
    server.stop()


def tracker_for(server, **kw) -> NatNetTracker:
    return NatNetTracker("127.0.0.1", port=server.port, **kw)


def test_frame_packet_reads_back_with_the_natnet_package():
    markers = np.array([[0.0, 0.0, 0.05], [np.nan] * 3, [0.001, 0.002, 0.11]])
    packet = frame_packet(42, 1.25, np.array([0.001, 0.002, 0.11]), markers, body_id=1, backbone_model=2)
    buf = PacketBuffer(packet)
    assert buf.read_uint16() == 7 and buf.read_uint16() == len(packet) - 4
    frame = DataFrame.read_from_buffer(buf, Version(3, 1, 0, 0))
    assert buf.pointer == len(packet)  # every byte consumed: the layout matches the reader
    assert frame.prefix.frame_number == 42 and frame.suffix.timestamp == 1.25
    (body,) = frame.rigid_bodies
    assert body.id_num == 1 and body.tracking_valid
    np.testing.assert_allclose(body.pos, [0.001, 0.002, 0.11], rtol=1e-6)
    lm = frame.labeled_markers
    assert [(m.model_id, m.marker_id, m.occluded) for m in lm] == [(2, 1, False), (2, 2, True), (2, 3, False)]


def test_tip_and_markers_in_mm_from_the_stream(stream):
    source, server = stream
    with tracker_for(server) as tracker:
        np.testing.assert_allclose(tracker.measure(), source.tip, atol=1e-4)  # float32 metres -> mm
        markers = tracker.measure_markers()
        np.testing.assert_allclose(markers, source.markers, atol=1e-4)
        assert tracker.server["natnet"].startswith("3.1")
        assert tracker.last_frame.number > 0


def test_measure_never_returns_a_frame_from_before_the_call(stream):
    source, server = stream
    with tracker_for(server) as tracker:
        for k in range(25):
            value = np.array([float(k), 0.0, 100.0])
            with source.lock:  # the robot moved: every later frame shows it
                source.tip = value
            np.testing.assert_allclose(tracker.measure(), value, atol=1e-4)


def test_settle_time_skips_frames_of_a_swinging_structure(stream):
    source, server = stream
    with tracker_for(server, settle_s=0.2) as tracker:
        t = time.monotonic()
        tracker.measure()
        assert tracker.last_frame.received - t >= 0.2
        assert make_tracker("natnet:127.0.0.1?settle_s=0.5").settle_s == 0.5


def test_averaging_frames(stream):
    source, server = stream
    with tracker_for(server, average=4) as tracker:
        np.testing.assert_allclose(tracker.measure(), source.tip, atol=1e-4)


def test_occluded_tip_raises_and_markers_are_nan(stream):
    source, server = stream
    with tracker_for(server, timeout=0.3) as tracker:
        with source.lock:
            source.tip = None
            source.markers[2] = np.nan
        with pytest.raises(OccludedError, match="rigid body 1 occluded"):
            tracker.measure()
        markers = tracker.measure_markers()
        assert np.isnan(markers[2]).all() and np.isfinite(np.delete(markers, 2, axis=0)).all()
        assert tracker.occluded_frames > 0


def test_a_stopped_stream_is_stale_not_a_number(stream):
    source, server = stream
    with tracker_for(server, timeout=0.3) as tracker:
        tracker.measure()
        server.stop()
        with pytest.raises(StaleFrameError, match="no new NatNet frame within 0.3 s"):
            tracker.measure()


def test_a_restarted_server_is_reconnected_and_its_frames_are_used(stream):
    """Motive restarted mid-run: it forgets its clients and numbers its frames from 1 again."""
    source, server = stream
    with tracker_for(server, timeout=0.3) as tracker:
        while tracker.last_frame is None or tracker.last_frame.number < 50:
            tracker.measure()
        port = server.port
        server.stop()
        moved = Source()
        moved.tip = np.array([5.0, -3.0, 108.0])
        restarted = []
        timer = threading.Timer(0.4, lambda: restarted.append(NatNetServer(moved, port=port, frame_rate=400.0).start()))
        timer.start()
        try:
            np.testing.assert_allclose(tracker.measure(), moved.tip, atol=1e-4)
            assert tracker.reconnects == 1 and tracker.last_frame.number <= restarted[0].frame_number  # its numbering
            np.testing.assert_allclose(tracker.measure(), moved.tip, atol=1e-4)
        finally:
            timer.join()
            for s in restarted:
                s.stop()


def test_a_server_that_does_not_come_back_is_a_clear_error_after_bounded_tries(stream):
    source, server = stream
    with tracker_for(server, timeout=0.2, reconnects=2) as tracker:
        tracker.measure()
        server.stop()
        began = time.monotonic()
        with pytest.raises(StaleFrameError, match=r"no new NatNet frame within 0.2 s .*2 reconnection tries failed"):
            tracker.measure()
        assert time.monotonic() - began < 2.0  # 0.2 s of silence and 2 tries of 0.2 s
        with pytest.raises(StaleFrameError, match="stopped streaming and does not answer"):
            tracker.measure()  # still gone: the next measurement tries again, then says so


def test_the_server_restarts_on_its_port_and_the_tracker_follows(stream):
    source, server = stream
    with tracker_for(server, timeout=0.3) as tracker:
        tracker.measure()
        port = server.port
        server.restart(down_s=0.2)
        assert server.port == port and server.restarts == 1
        np.testing.assert_allclose(tracker.measure(), source.tip, atol=1e-4)
        assert tracker.reconnects == 1 and server.clients


def test_a_restart_while_measurements_run_is_followed(stream):
    """The server stops a moment after a measurement began (one frame of the call already in)."""
    source, server = stream
    with tracker_for(server, timeout=0.3) as tracker:
        tracker.measure()
        timer = threading.Timer(0.05, lambda: server.restart(down_s=0.1))
        timer.start()
        try:
            for _ in range(120):
                np.testing.assert_allclose(tracker.measure(), source.tip, atol=1e-4)
        finally:
            timer.join()
        assert tracker.reconnects == 1


def test_reconnects_is_a_tracker_option():
    assert make_tracker("natnet:127.0.0.1?reconnects=0").reconnects_allowed == 0
    with pytest.raises(ValueError, match="reconnects must be a whole number >= 0, got -1"):
        NatNetTracker(reconnects=-1)


def test_replayed_frames_are_ignored(stream):
    source, server = stream
    with tracker_for(server, timeout=0.3) as tracker:
        while tracker.last_frame is None or tracker.last_frame.number < 300:
            tracker.measure()
        server.frame_number = 0  # the stream restarts its numbering: its frames look old
        with pytest.raises(StaleFrameError):
            tracker.measure()
        assert tracker.replayed > 0


def test_no_server_is_a_clear_error():
    with pytest.raises(TrackerError, match="no NatNet server answered within 0.3 s"):
        NatNetTracker("127.0.0.1", port=9, connect_timeout=0.3).connect()


def test_tracker_specs():
    t = make_tracker("natnet:10.0.0.5:1600?body=3&markers=4&average=2&timeout=0.5")
    assert (t.host, t.port, t.body, t.markers, t.average, t.timeout) == ("10.0.0.5", 1600, 3, 4, 2, 0.5)
    assert make_tracker("natnet:127.0.0.1").port == 1510
    with pytest.raises(SpecError, match="unknown kind 'vicon'"):
        make_tracker("vicon:1.2.3.4")
    with pytest.raises(SpecError, match="unknown option 'bodyy'"):
        make_tracker("natnet:127.0.0.1?bodyy=1")
    with pytest.raises(SpecError, match="port 'x' is not an integer"):
        make_tracker("natnet:127.0.0.1:x")
    assert make_tracker("natnet:127.0.0.1?tip_marker=2:6").tip_marker == (2, 6)
    with pytest.raises(SpecError, match="tip_marker='6' must be MODEL:MARKER"):
        make_tracker("natnet:127.0.0.1?tip_marker=6")
    assert make_tracker("natnet:127.0.0.1?multicast=1").multicast is True


def test_tip_as_a_labelled_marker(stream):
    source, server = stream
    with tracker_for(server, tip_marker=(2, 6), timeout=0.3) as tracker:
        np.testing.assert_allclose(tracker.measure(), source.markers[5], atol=1e-4)
        with source.lock:
            source.markers[5] = np.nan  # the tip marker is hidden; the rigid body does not count
        with pytest.raises(OccludedError, match="labelled marker 2:6 occluded"):
            tracker.measure()


# --------------------------------------------------------------------- simulated tracker
def test_simulated_tracker_noise_is_seeded_and_has_its_std():
    robot = make_robot("sim:structure1", seed=0)
    robot.move([3.0, 0.0, 1.0])
    a = SimulatedTracker(robot, noise_std=0.2, seed=5)
    b = SimulatedTracker(robot, noise_std=0.2, seed=5)
    samples = np.array([a.measure() for _ in range(3000)])
    np.testing.assert_array_equal(samples[:10], [b.measure() for _ in range(10)])
    np.testing.assert_allclose(samples.mean(axis=0), robot.true_tip(), atol=0.02)
    np.testing.assert_allclose(samples.std(axis=0), 0.2, rtol=0.08)


def test_a_motion_whose_pull_adds_up_past_the_rail_is_still_seen():
    # Structure 2 keeps a bend after homing; moving the cables to their rail end from there adds up
    # to more than the rail while the runners travel: the frames show the structure's own pose.
    robot = make_robot("sim:structure2", seed=0)
    robot.move([0.0, 0.0, 10.0])
    robot.home()
    held = robot.effective_pull()
    assert held.max() > 0.1
    tracker = SimulatedTracker(robot, noise_std=0.0)
    extra = np.array([10.0, 10.0, 10.0]) - np.minimum(held, 0.0)  # the runners' travel so far
    tip, _ = tracker.sample(lambda: extra)
    pull = np.maximum(held + extra, 0.0)
    assert pull.max() > 10.1
    np.testing.assert_allclose(tip, robot.model.forward(pull, extrapolate=True), atol=1e-9)


def test_simulated_tracker_does_not_disturb_the_robots_randomness():
    r1, r2 = make_robot("sim:structure2", seed=3), make_robot("sim:structure2", seed=3)
    tracker = SimulatedTracker(r1, seed=0)
    for d in ([4.0, 0.0, 1.0], [0.0, 6.0, 2.0]):
        for r in (r1, r2):
            r.home()
            r.move(d)
        for _ in range(50):
            tracker.sample()
        np.testing.assert_array_equal(r1.true_tip(), r2.true_tip())


def test_simulated_dropouts():
    robot = make_robot("sim:structure1", seed=0)
    tracker = SimulatedTracker(robot, dropout=0.3, seed=1)
    hidden = np.mean([np.isnan(tracker.measure_markers()).any(axis=1).mean() for _ in range(500)])
    assert hidden == pytest.approx(0.3, abs=0.03)
    assert np.isfinite(tracker.measure()).all()  # an occluded frame is retried, not returned
    blind = SimulatedTracker(robot, dropout=0.99, seed=1, max_frames=3)
    with pytest.raises(OccludedError, match="occluded in 3 consecutive frames"):
        for _ in range(20):
            blind.measure()
    with pytest.raises(ValueError, match="dropout"):
        SimulatedTracker(robot, dropout=1.5)


def test_a_damaged_packet_that_claims_a_huge_array_is_dropped_at_once():
    """natnet builds a struct format of the count a packet claims: 2**31 floats was a multi-GB
    string and a stall of up to a minute. The tracker bounds the read by the bytes left."""
    import struct

    from natnet.packet_buffer import PacketBuffer

    from tendonlab.tracking.natnet import NatNetTracker

    NatNetTracker("127.0.0.1", timeout=0.01)  # installs the bound
    buffer = PacketBuffer(bytes(16))
    assert buffer.read_float32_array(2) == (0.0, 0.0)
    with pytest.raises(struct.error, match="asks for 2147483648 floats with 8 bytes left"):
        buffer.read_float32_array(2**31)

"""Fuzz every reader with random bytes and random mutations of valid files: each one either
returns a correct result or raises a clear tendonlab error (a ValueError or RuntimeError kind
defined in tendonlab); no other exception type escapes. Examples are bounded so the file runs in
well under a minute; the examples that once escaped are kept as explicit ``@example`` s."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from natnet import DataFrame
from natnet.packet_buffer import PacketBuffer
from natnet.version import Version
from safetensors.numpy import save_file

from tendonlab.bench import protocol as P
from tendonlab.control.journal import JOURNAL_FORMAT, parse_journal, seal
from tendonlab.control.learned.checkpoint import (
    HEADER_KEY,
    SUPERVISED,
    read_agent,
    read_checkpoint,
    write_agent,
    write_checkpoint,
)
from tendonlab.data import Dataset, read_dataset
from tendonlab.kinematics.calibrated import CalibratedModel, load_calibrated_model
from tendonlab.kinematics.constant_curvature import ConstantCurvature
from tendonlab.kinematics.grid import action_grid
from tendonlab.robots import make_robot
from tendonlab.tracking.natnet import NatNetTracker
from tendonlab.trajectories import Trajectory, load_trajectory
from tendonlab.virtual.natnet_server import NAT_FRAMEOFDATA, PROTOCOL, frame_packet
from tendonlab.virtual.plc import VirtualPLC

FUZZ = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])

#: One edit of a byte string: (kind, position, byte); positions wrap around the length.
EDITS = st.lists(
    st.tuples(st.sampled_from(["flip", "set", "insert", "delete", "cut", "dup"]), st.integers(0, 1 << 20), st.integers(0, 255)),
    min_size=1,
    max_size=6,
)


def mutate(data: bytes, edits) -> bytes:
    """``data`` with each edit applied in turn: flip a bit, set/insert/delete a byte, cut the
    rest, or duplicate a stretch."""
    out = bytearray(data)
    for kind, pos, byte in edits:
        i = pos % (len(out) + 1)
        if kind == "insert":
            out.insert(i, byte)
        elif not out:
            continue
        elif kind == "flip":
            out[i % len(out)] ^= 1 << (byte % 8)
        elif kind == "set":
            out[i % len(out)] = byte
        elif kind == "delete":
            del out[i % len(out)]
        elif kind == "cut":
            del out[i:]
        elif kind == "dup":
            out[i:i] = out[i:i + 1 + byte % 16]
    return bytes(out)


def tendonlab_error(exc: BaseException) -> bool:
    """Whether ``exc`` is a clear tendonlab error: a ValueError/RuntimeError kind of tendonlab's."""
    return isinstance(exc, (ValueError, RuntimeError)) and type(exc).__module__.startswith("tendonlab.")


def read_or_refuse(read, *args):
    """``read(*args)``, or None if it raised a tendonlab error; any other exception fails the test."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return read(*args)
    except Exception as exc:
        if tendonlab_error(exc):
            assert str(exc), f"{type(exc).__name__} without a message"
            return None
        raise AssertionError(f"{type(exc).__name__} escaped {read.__name__}: {exc}") from exc


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    return tmp_path_factory.mktemp("fuzz")


def small_dataset() -> Dataset:
    actions = action_grid(3, 2.5, 10.0)[:6]
    return Dataset(actions, ConstantCurvature().forward(actions), {"frame": "base"})


# --------------------------------------------------------------------------- dataset files
@pytest.mark.parametrize("name", ["d.csv", "d.txt", "d.parquet"])
@FUZZ
@given(edits=EDITS, random=st.booleans(), noise=st.binary(max_size=300))
@example(edits=[("flip", 750, 7)], random=False, noise=b"")  # a column name that is not UTF-8 (Parquet)
def test_dataset_readers(folder, name, edits, random, noise):
    path = folder / name
    valid = folder / f"valid-{name}"
    if not valid.exists():
        small_dataset().save(valid)
    path.write_bytes(noise if random else mutate(valid.read_bytes(), edits))
    data = read_or_refuse(read_dataset, path)
    if data is not None:
        assert data.actions.shape[1] >= 3 and data.tips.shape == (len(data.actions), 3)
        assert np.isfinite(data.actions).all() and np.isfinite(data.tips).all()


# --------------------------------------------------------------------------- trajectories
@FUZZ
@given(edits=EDITS, random=st.booleans(), noise=st.binary(max_size=300))
def test_trajectory_reader(folder, edits, random, noise):
    valid = folder / "valid-traj.csv"
    if not valid.exists():
        Trajectory(np.array([[1.0, 2.0, 100.0], [1.5, 2.5, 99.0], [0.0, 0.0, 101.0]])).save(valid)
    path = folder / "traj.csv"
    path.write_bytes(noise if random else mutate(valid.read_bytes(), edits))
    traj = read_or_refuse(load_trajectory, path)
    if traj is not None:
        assert traj.points.ndim == 2 and traj.points.shape[1] == 3 and len(traj.points) > 0


# --------------------------------------------------------------------------- calibration
def _calibration_text() -> str:
    model = CalibratedModel(ConstantCurvature(), np.eye(3), np.array([1.0, 2.0, 3.0]), (0, 1, 2), slack=[0.1, 0.0, 0.2])
    return json.dumps({"calibrated_model": model.to_dict()}, indent=1)


@FUZZ
@given(edits=EDITS, random=st.booleans(), noise=st.binary(max_size=300))
@example(edits=[("set", 0, 0xFF)], random=False, noise=b"")
def test_calibration_reader(folder, edits, random, noise):
    path = folder / "calibration.json"
    path.write_bytes(noise if random else mutate(_calibration_text().encode(), edits))
    model = read_or_refuse(load_calibrated_model, path)
    if model is not None:
        assert model.n_cables >= 3 and np.isfinite(model.forward(np.zeros(model.n_cables))).all()


@FUZZ
@given(field=st.sampled_from(["n_cables", "cable_radius", "length", "max_displacement", "cable_angle_offset"]),
       value=st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-10**400, 10**400), st.text(max_size=5),
                       st.none(), st.booleans(), st.lists(st.integers(), max_size=2)))
@example(field="n_cables", value=float("inf"))
@example(field="n_cables", value=float("nan"))
@example(field="n_cables", value=24128637702.0)
@example(field="n_cables", value=24128637702)
def test_calibration_fields(folder, field, value):
    data = json.loads(_calibration_text())
    data["calibrated_model"]["model"][field] = value
    path = folder / "calibration-field.json"
    path.write_text(json.dumps(data))
    read_or_refuse(load_calibrated_model, path)


# --------------------------------------------------------------------------- collection journal
GRID = action_grid(3, 2.5, 5.0)


def _journal() -> bytes:
    header = seal(json.dumps({"journal": JOURNAL_FORMAT, "config": {"step": 2.5}}))
    model = ConstantCurvature()
    rows = b"".join(
        seal(",".join([str(k), *(repr(float(v)) for v in a), *(repr(float(v)) for v in model.forward(a))]))
        for k, a in enumerate(GRID[:5])
    )
    return header + rows


@FUZZ
@given(edits=EDITS, random=st.booleans(), noise=st.binary(max_size=300))
def test_journal_reader(edits, random, noise):
    content = noise if random else mutate(_journal(), edits)
    result = read_or_refuse(parse_journal, content, GRID)
    if result is not None:
        rows = result.rows
        assert rows.shape[1] == 1 + 3 + 3 and result.good_bytes <= len(content)
        np.testing.assert_array_equal(rows[:, 0], np.arange(len(rows)))
        np.testing.assert_allclose(rows[:, 1:4], GRID[: len(rows)], atol=1e-9)
        # every row kept is one the valid journal holds
        assert content[: result.good_bytes] == _journal()[: result.good_bytes]


# --------------------------------------------------------------------------- checkpoints
@FUZZ
@given(edits=EDITS, random=st.booleans(), noise=st.binary(max_size=300))
def test_checkpoint_reader(folder, edits, random, noise):
    valid = folder / "valid.safetensors"
    if not valid.exists():
        write_checkpoint(valid, SUPERVISED, {"n_cables": 3}, {"w": np.eye(3, dtype=np.float32)})
    path = folder / "model.safetensors"
    path.write_bytes(noise if random else mutate(valid.read_bytes(), edits))
    read_or_refuse(read_checkpoint, path)


@FUZZ
@given(edits=EDITS)
def test_checkpoint_header(folder, edits):
    """The JSON header inside an intact safetensors file, mutated."""
    header = json.dumps({"format": SUPERVISED.name, "version": 2, "n_cables": 3, "sha256": "0" * 64}).encode()
    path = folder / "header.safetensors"
    text = mutate(header, edits).decode("utf-8", errors="replace")
    save_file({"w": np.eye(2, dtype=np.float32)}, str(path), metadata={HEADER_KEY: text})
    read_or_refuse(read_checkpoint, path)


@FUZZ
@given(edits=EDITS, random=st.booleans(), noise=st.binary(max_size=300))
def test_agent_reader(folder, edits, random, noise):
    agent = folder / "agent"
    if not agent.exists():
        write_agent(agent, {"preset": {"name": "x"}}, {"w": np.arange(6, dtype=np.float32).reshape(2, 3)})
        (folder / "agent.json.valid").write_bytes((agent / "agent.json").read_bytes())
    valid = (folder / "agent.json.valid").read_bytes()
    (agent / "agent.json").write_bytes(noise if random else mutate(valid, edits))
    try:
        read_or_refuse(read_agent, agent)
    finally:
        (agent / "agent.json").write_bytes(valid)


# --------------------------------------------------------------------------- bench protocol
LINES = [
    P.encode(7, P.MOVE, "+1.0000", "-0.5000", "+0.0000", session="ab12"),
    P.encode(8, P.HOME, session="ab12"),
    P.encode(1, P.OPEN, session="ab12"),
    P.encode(2, P.STATUS),
    P.encode(3, P.ID),
    P.encode(9, P.ACK, session="ab12"),
    P.encode(9, P.STAT, "IDLE", 9, "+0.0000", "+0.0000", "+0.0000", "000", "SELF"),
    P.encode(9, P.ERR, P.E_RANGE, 1, "+99.0000", "30"),
]


@FUZZ
@given(line=st.sampled_from(LINES), edits=EDITS, random=st.booleans(), noise=st.binary(max_size=200))
def test_protocol_decode_and_line_reader(line, edits, random, noise):
    data = noise if random else mutate(line, edits)
    msg = read_or_refuse(P.decode, data)
    if msg is not None:
        assert P.encode(msg.seq, msg.verb, *msg.fields, session=msg.session).rstrip(b"\r\n") == data.rstrip(b"\r\n")
    reader = P.LineReader()
    for message in read_or_refuse(reader.feed, data + b"\n") or []:
        assert isinstance(message, P.Message)


@FUZZ
@given(lines=st.lists(st.tuples(st.sampled_from(LINES), EDITS), min_size=1, max_size=5))
def test_plc_handles_any_line(lines):
    plc = VirtualPLC(make_robot("cc"), speed=None)
    plc.handle(P.decode(P.encode(1, P.OPEN, session="ab12")), 0.0, "pc")
    for t, (line, edits) in enumerate(lines, start=1):
        data = mutate(line, edits)
        try:
            msg = P.decode(data)
        except P.ProtocolError as exc:
            replies = [plc.bad_line(str(exc))]
        else:
            replies = read_or_refuse(plc.handle, msg, float(t), "pc")
        for reply in replies or []:
            P.decode(reply)  # every reply is itself a valid line
    assert np.all(np.abs(plc.position_mm) <= plc.range_mm + 1e-9)


# --------------------------------------------------------------------------- NatNet packets
def _frame() -> bytes:
    markers = np.array([[0.0, 0.0, 0.05], [0.001, 0.0, 0.1]])
    return frame_packet(12, 0.5, np.array([0.002, 0.001, 0.11]), markers)


class _PacketClient:
    """Stands in for a connected ``natnet.NatNetClient``: ``update_sync`` unpacks the queued
    packets exactly as the client does (``DataFrame.read_from_buffer``) and calls the handler."""

    def __init__(self, handler) -> None:
        self.handler = handler
        self.packets: list[bytes] = []

    def update_sync(self) -> None:
        while self.packets:
            buffer = PacketBuffer(self.packets.pop(0))
            message_id = buffer.read_uint16()
            buffer.read_uint16()
            if message_id == NAT_FRAMEOFDATA:
                self.handler(DataFrame.read_from_buffer(buffer, _version()))


def _version() -> Version:
    return Version(*PROTOCOL)


@FUZZ
@given(edits=EDITS, random=st.booleans(), noise=st.binary(max_size=200))
@example(edits=[("flip", 0, 0)], random=True, noise=b"")
@example(edits=[("cut", 20, 0)], random=False, noise=b"")
@example(edits=[("dup", 596, 66)] * 3, random=False, noise=b"")  # claimed a multi-GB array: a 55 s stall
def test_natnet_packets(edits, random, noise):
    tracker = NatNetTracker("127.0.0.1", timeout=0.01, markers=2)
    client = _PacketClient(tracker._on_frame)
    tracker._client = client
    packet = noise if random else mutate(_frame(), edits)
    client.packets = [packet, _frame()]
    read_or_refuse(tracker._pump, 0.0)
    read_or_refuse(tracker._pump, 0.0)  # a bad packet is dropped; the good one after it still arrives
    frame = tracker.last_frame
    assert frame is not None and (frame.tip is None or np.isfinite(frame.tip).all())

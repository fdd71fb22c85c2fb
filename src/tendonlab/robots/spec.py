"""Robot SPEC strings of the CLI: ``KIND[:ARGUMENT][?key=value&...]``, one table (:data:`ROBOTS`).

* ``cc``                  the nominal constant-curvature model, noise-free (``cc:CAL.json``: calibrated)
* ``cosserat``            the nominal Cosserat rod, noise-free (``cosserat:CAL.json``: calibrated)
* ``sim:structure1..3``   the simulated thesis structures (see :data:`STRUCTURES`)
* ``sim:two-segment``     a simulated two-segment robot of six cables (see :data:`MULTI_SEGMENT`)
* ``twin:PATH``           a data twin of a measured grid dataset (:mod:`tendonlab.robots.twin`)
* ``bench:URL``           the test bench's PLC at a pyserial URL (:mod:`tendonlab.robots.bench`)

A factory gets ``(argument, options)``: ``options`` holds ``name`` (the SPEC), the SPEC's typed
options, ``seed`` and whatever the caller passes (``tracker``). The twin and the bench modules are
imported only when such a robot is built.
"""

from __future__ import annotations

from pathlib import Path

from tendonlab.errors import SpecError
from tendonlab.kinematics import ConstantCurvature
from tendonlab.kinematics.base import ForwardMap
from tendonlab.kinematics.calibrated import load_calibrated_model, model_kind
from tendonlab.robots.base import Robot
from tendonlab.robots.simulated import PRESETS, NonIdealities, SimulatedRobot
from tendonlab.spec import Kind, Option, Registry


def _structure(name: str) -> str:
    """The ``sim:`` argument: a key of :data:`~tendonlab.robots.simulated.PRESETS`."""
    if name not in PRESETS:
        raise ValueError(f"unknown structure {name!r}")
    return name


#: Link options of ``bench:URL?key=value`` (the rest of the query stays in the URL, for pyserial).
BENCH_OPTIONS = (
    Option("ack_timeout", float, "s to wait for the first reply, default 0.5"),
    Option("done_margin", float, "s added to 1.5 x a move's duration to wait for DONE, default 2"),
    Option("retries", int, "resends of one command's line, default 5"),
    Option("busy_timeout", float, "s to wait for a BUSY PLC, default 30"),
    Option("reconnect_timeout", float, "s to reopen a lost link, default 5"),
    Option("backoff", float, "factor stretching the waits on each retry, default 1.5"),
    Option("baudrate", int, "serial baud rate, default 115200 (Modbus RTU: 19200)"),
    Option("baud", int, "the same as baudrate", dest="baudrate"),
    Option("map", Path, "Modbus only: the register map TOML, default the reference map", dest="register_map"),
    Option("heartbeat_timeout", float, "Modbus only: s the PLC's heartbeat may stand still, default 1"),
    Option("owner_wait", float, "Modbus only: s to wait for another program's ownership to end, default the PLC's lease + 1"),
)

ROBOTS = Registry(
    "robot",
    (
        Kind(
            "cc",
            "tendonlab.robots.spec:cc_robot",
            "constant-curvature model, noise-free; cc:CALIBRATION.json for a calibrated one",
            argument=Option("CALIBRATION", help="a calibration JSON of tendonlab calibrate"),
        ),
        Kind(
            "cosserat",
            "tendonlab.robots.spec:cosserat_robot",
            "Cosserat-rod model, noise-free; cosserat:CALIBRATION.json for one calibrated by tendonlab calibrate --model cosserat",
            argument=Option("CALIBRATION", help="a calibration JSON of tendonlab calibrate --model cosserat"),
        ),
        Kind(
            "sim",
            "tendonlab.robots.spec:sim_robot",
            "simulated robot: the thesis structures sim:structure1, sim:structure2, sim:structure3; "
            "sim:two-segment (two segments, six cables)",
            argument=Option("STRUCTURE", _structure, metavar="STRUCTURE", what=f"one of {', '.join(PRESETS)}"),
            required=True,
        ),
        Kind(
            "twin",
            "tendonlab.robots.twin:twin_robot",
            "data twin of a measured grid dataset: twin:PATH (any dataset file, ARM-Lab included), "
            "options twin:PATH?noise=MM&repeat=MM&calibration=CAL.json",
            argument=Option("PATH", help="a dataset path, e.g. twin:../shared/data/armlab/measured.csv"),
            required=True,
            options=(
                Option("noise", float, "mm, Gaussian tracker noise per axis on every measurement", dest="noise_std"),
                Option("repeat", float, "mm, Gaussian pose scatter drawn once per move", dest="repeat_std"),
                Option("calibration", str, "calibration JSON of the equal-pull model"),
                Option("format", str, "dataset format, default: from the file"),
            ),
        ),
        Kind(
            "bench",
            "tendonlab.robots.bench:bench_robot",
            "the test bench's PLC at a pyserial URL: bench:/dev/ttyUSB0 or bench:socket://127.0.0.1:PORT; "
            "over Modbus: bench:modbus-tcp://HOST:PORT?map=MAP.toml or bench:modbus-rtu:///dev/ttyUSB0?baud=19200; "
            "measure with --tracker natnet:HOST",
            argument=Option(
                "URL",
                help="the PLC's pyserial URL (bench:/dev/ttyUSB0, bench:socket://127.0.0.1:5020) or Modbus URL "
                "(bench:modbus-tcp://HOST:PORT, bench:modbus-rtu:///dev/ttyUSB0)",
            ),
            required=True,
            options=BENCH_OPTIONS,
            pass_unknown=True,
        ),
    ),
)


def make_robot(spec: str, **options) -> Robot:
    """Build the robot a SPEC names, e.g. ``make_robot("sim:structure2", seed=0)``.

    ``options``: ``seed`` (simulated non-idealities, twin noise) and ``tracker`` (bench).
    Raises :class:`SpecError` naming the SPEC and the valid kinds or options.

    Example::

        sim = make_robot("sim:structure2", seed=0)                            # a simulated structure
        twin = make_robot("twin:../shared/data/armlab/measured.csv?noise=0.1")  # quote ? and & in a shell
        # the real bench: make_robot("bench:/dev/ttyUSB0", tracker="natnet:192.168.1.10")
    """
    return ROBOTS.make(spec, **options)


def model_for(spec: str) -> ForwardMap:
    """The noise-free map behind a robot SPEC (:attr:`Robot.model`): the kinematic model of
    ``cc``, ``cc:FILE`` and ``sim:...`` robots, the data twin itself for ``twin:PATH``.

    The map takes displacements ``(N, n)`` mm to tips ``(N, 3)`` mm in the robot's frame.
    Raises :class:`SpecError` for a robot without one (the bench).

    Examples
    --------
    >>> model = model_for("sim:structure1")
    >>> model.forward([0.0, 0.0, 0.0]).round(3).tolist()
    [0.0, 0.0, 110.0]
    >>> model_for("bench:/dev/ttyUSB0")
    Traceback (most recent call last):
    ...
    tendonlab.errors.SpecError: robot SPEC 'bench:/dev/ttyUSB0': bench:/dev/ttyUSB0 has no kinematic model (only measurements)
    """
    robot = make_robot(spec)
    if robot.model is None:
        raise SpecError(f"robot SPEC {spec!r}: {robot.name} has no kinematic model (only measurements)")
    return robot.model


def cc_robot(argument: str | None, options: dict) -> SimulatedRobot:
    """Factory of the robot SPEC ``cc[:CALIBRATION.json]``: the nominal constant-curvature model
    (base frame), or the calibrated one of a calibration JSON (tracker frame), noise-free;
    ``options``: ``name``, ``seed``.

    Examples
    --------
    >>> robot = cc_robot(None, {"name": "cc", "seed": 0})
    >>> _ = robot.move([0.0, 0.0, 0.0])
    >>> robot.measure().round(3).tolist(), robot.frame
    ([0.0, 0.0, 110.0], 'base')
    """
    if argument is None:
        return SimulatedRobot(ConstantCurvature(), NonIdealities.ideal(), seed=options.get("seed"), name=options["name"])
    return _calibrated_robot(argument, "cc", options)


def cosserat_robot(argument: str | None, options: dict) -> SimulatedRobot:
    """Factory of the robot SPEC ``cosserat[:CALIBRATION.json]``: the nominal Cosserat rod (base
    frame), or the one calibrated by ``tendonlab calibrate --model cosserat`` (tracker frame),
    noise-free; ``options``: ``name``, ``seed``.

    Examples
    --------
    >>> robot = cosserat_robot(None, {"name": "cosserat", "seed": 0})
    >>> robot.name, type(robot.model).__name__, robot.frame
    ('cosserat', 'CosseratRod', 'base')
    """
    if argument is None:
        from tendonlab.kinematics.cosserat import CosseratRod  # lazy: torch

        return SimulatedRobot(CosseratRod(), NonIdealities.ideal(), seed=options.get("seed"), name=options["name"])
    return _calibrated_robot(argument, "cosserat", options)


def _calibrated_robot(path: str, kind: str, options: dict) -> SimulatedRobot:
    """The noise-free robot of a calibration file of model ``kind`` (``"cc"`` or ``"cosserat"``),
    in the model's (tracker) frame."""
    model = load_calibrated_model(path)
    found = model_kind(model)
    if found != kind:
        raise SpecError(f"robot SPEC {options['name']!r}: {path} is a {found} calibration; use {found}:{path}")
    return SimulatedRobot(model, NonIdealities.ideal(), seed=options.get("seed"), name=options["name"])


def sim_robot(argument: str, options: dict) -> SimulatedRobot:
    """Factory of the robot SPEC ``sim:NAME``: a simulated preset (``argument`` a key of
    :data:`~tendonlab.robots.simulated.PRESETS`: the thesis structures, the two-segment robot), its
    non-idealities seeded by ``options["seed"]``.

    Examples
    --------
    >>> robot = sim_robot("structure1", {"name": "sim:structure1", "seed": 0})
    >>> robot.name, robot.n_cables, robot.move([0.0, 5.0, 0.0]).shape
    ('sim:structure1', 3, (3,))
    """
    return PRESETS[argument].robot(seed=options.get("seed"))

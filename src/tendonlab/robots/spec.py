"""Robot SPEC strings of the CLI: ``KIND`` or ``KIND:ARGUMENT``.

* ``cc``                  the nominal constant-curvature model, noise-free
* ``sim:structure1..3``   the simulated thesis structures (see :data:`STRUCTURES`)

Each kind is a factory ``(argument, options) -> Robot``; other modules add theirs with
:func:`register_robot_kind`. ``options`` holds ``seed`` and whatever the CLI passes (``tracker``).
"""

from __future__ import annotations

from typing import Callable

from tendonlab.errors import SpecError
from tendonlab.robots.base import Robot
from tendonlab.robots.simulated import STRUCTURES, NonIdealities, SimulatedRobot

RobotFactory = Callable[[str | None, dict], Robot]
_KINDS: dict[str, tuple[RobotFactory, str]] = {}


def register_robot_kind(kind: str, factory: RobotFactory, help: str) -> None:
    _KINDS[kind] = (factory, help)


def robot_kinds() -> dict[str, str]:
    """Known kinds and their one-line help, for ``--help`` texts and error messages."""
    return {kind: help for kind, (_, help) in _KINDS.items()}


def make_robot(spec: str, **options) -> Robot:
    """Build the robot a SPEC names, e.g. ``make_robot("sim:structure2", seed=0)``."""
    kind, _, argument = spec.partition(":")
    if kind not in _KINDS:
        known = ", ".join(f"{k} ({h})" for k, h in robot_kinds().items())
        raise SpecError(f"robot SPEC {spec!r}: unknown kind {kind!r}; known kinds: {known}")
    factory, _ = _KINDS[kind]
    return factory(argument or None, options)


def _cc(argument: str | None, options: dict) -> Robot:
    from tendonlab.kinematics import ConstantCurvature

    if argument is None:
        return SimulatedRobot(ConstantCurvature(), NonIdealities.ideal(), seed=options.get("seed"), name="cc")
    from tendonlab.kinematics.calibration import load_calibrated_model  # added by the calibration work

    model = load_calibrated_model(argument)
    robot = SimulatedRobot(model, NonIdealities.ideal(), seed=options.get("seed"), name=f"cc:{argument}")
    robot.frame = getattr(model, "frame", robot.frame)  # calibrated models answer in the tracker frame
    return robot


def _sim(argument: str | None, options: dict) -> Robot:
    if argument not in STRUCTURES:
        raise SpecError(f"robot SPEC 'sim:{argument}': unknown structure; choose one of {', '.join(STRUCTURES)}")
    return STRUCTURES[argument].robot(seed=options.get("seed"))


register_robot_kind("cc", _cc, "constant-curvature model, noise-free; cc:CALIBRATION.json for a calibrated one")
register_robot_kind("sim", _sim, "simulated thesis structure: sim:structure1, sim:structure2, sim:structure3")


def _twin(argument: str | None, options: dict) -> Robot:
    from tendonlab.robots.twin import make_twin  # imported on use: scipy only when a twin is built

    return make_twin(argument, options)


register_robot_kind(
    "twin",
    _twin,
    "data twin of a measured grid dataset: twin:PATH (any dataset file, ARM-Lab included), "
    "options twin:PATH?noise=MM&repeat=MM&calibration=CAL.json",
)


def _bench(argument: str | None, options: dict) -> Robot:
    from tendonlab.robots.bench import bench_factory  # pyserial loads only when a bench is built

    return bench_factory(argument, options)


register_robot_kind(
    "bench",
    _bench,
    "the test bench's PLC at a pyserial URL: bench:/dev/ttyUSB0 or bench:socket://127.0.0.1:PORT; "
    "measure with --tracker natnet:HOST",
)

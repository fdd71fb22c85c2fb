"""Controller SPEC strings of the CLI: ``KIND[:ARGUMENT]``, one table (:data:`CONTROLLERS`).

* ``cc``, ``cc:CALIBRATION.json``  analytic constant-curvature IK (:mod:`tendonlab.control.analytic`)
* ``pcc[?direction=X,Y,Z]``        analytic piecewise constant-curvature IK, least total pull (or
                                   the least angle of the tip to a direction)
* ``cosserat[:CALIBRATION.json]``  numerical IK of the Cosserat rod (:mod:`tendonlab.control.analytic`)
* ``model:PATH[?refine=K]``        a learned inverse model (:mod:`tendonlab.control.learned`)
* ``agent:PATH``                   a trained RL agent (:mod:`tendonlab.control.rl.controller`)

Each factory's module is imported only when its kind is built: ``make_controller("cc")``
imports neither torch nor gymnasium. A factory gets ``(argument, options)``; ``options`` holds
``name`` (the SPEC) and what the caller passes: ``robot`` (the robot it will drive),
``nearest``, ``max_distance`` (mm), and for agents ``budget``, ``stop_mm``, ``frame_fit``.
"""

from __future__ import annotations

import numpy as np

from tendonlab.control.base import Controller
from tendonlab.spec import Kind, Option, Registry


def parse_direction(text: str) -> tuple[float, float, float]:
    """``"X,Y,Z"`` -> a unit vector (normalised), for the ``direction`` option of the ``pcc`` SPEC;
    ValueError unless three finite numbers, not all zero.

    Examples
    --------
    >>> parse_direction("0,0,2")
    (0.0, 0.0, 1.0)
    """
    try:
        v = np.array([float(p) for p in text.split(",")])
    except ValueError:
        v = np.empty(0)
    if v.shape != (3,) or not np.isfinite(v).all() or not np.linalg.norm(v) > 0:
        raise ValueError(f"{text!r} is not three numbers X,Y,Z, not all zero")
    return tuple(float(x) for x in v / np.linalg.norm(v))


def parse_margin(text: str) -> float:
    """A margin ``MM`` (mm, finite, ``>= 0``) of ``pcc?taut=MM``.

    Examples
    --------
    >>> parse_margin("0.2")
    0.2
    """
    try:
        v = float(text)
    except ValueError:
        v = float("nan")
    if not (np.isfinite(v) and v >= 0.0):
        raise ValueError(f"{text!r} is not a margin in mm, >= 0")
    return v


CONTROLLERS = Registry(
    "controller",
    (
        Kind(
            "cc",
            "tendonlab.control.analytic:cc_controller",
            "analytic constant-curvature IK: cc (nominal, base frame) or cc:CALIBRATION.json (tracker frame)",
            argument=Option("CALIBRATION", help="a calibration JSON of tendonlab calibrate"),
        ),
        Kind(
            "pcc",
            "tendonlab.control.analytic:pcc_controller",
            "analytic piecewise constant-curvature IK with the least total pull (multi-segment robots, base frame), "
            "or pcc?direction=X,Y,Z: the tip tangent closest in angle to that direction, "
            "or pcc?taut=MM: the least pull with every cable taut",
            options=(Option("direction", parse_direction, "desired tip direction, base frame (normalised); "
                            "the least angle to it replaces the least pull", metavar="X,Y,Z",
                            what="three numbers X,Y,Z, not all zero"),
                     Option("taut", parse_margin, "keep every cable taut, each segment compressed by at least "
                            "this margin (mm); the least pull among those commands", metavar="MM",
                            what="a margin in mm, >= 0")),
        ),
        Kind(
            "cosserat",
            "tendonlab.control.analytic:cosserat_controller",
            "Cosserat-rod IK (numerical): cosserat (nominal, base frame) or cosserat:CALIBRATION.json (tracker frame)",
            argument=Option("CALIBRATION", help="a calibration JSON of tendonlab calibrate --model cosserat"),
        ),
        Kind(
            "model",
            "tendonlab.control.learned.controller:model_controller",
            "learned inverse model: model:PATH.safetensors (option ?refine=K)",
            argument=Option("PATH", help="a checkpoint, e.g. model:runs/sl/model.safetensors"),
            required=True,
            options=(Option("refine", int, "Gauss-Newton refinement steps on the model's forward net"),),
        ),
        Kind(
            "agent",
            "tendonlab.control.rl.controller:agent_controller",
            "a trained RL agent folder: agent:PATH (closed loop, step budget)",
            argument=Option("PATH", help="the folder of a trained agent (tendonlab train rl --out PATH)"),
            required=True,
        ),
    ),
)


def make_controller(spec: str, **options) -> Controller:
    """Build the controller a SPEC names, e.g. ``make_controller("cc", robot=robot)``.

    Raises :class:`~tendonlab.errors.SpecError` naming the SPEC and the valid kinds or options.

    Example::

        from tendonlab import make_robot
        robot = make_robot("sim:structure1", seed=0)
        cc = make_controller("cc", robot=robot)           # the analytic inverse of the robot's model
        cc.predict([[5.0, 0.0, 105.0]])                   # (1, 3) mm
        # a trained model: make_controller("learned:model.safetensors")
    """
    return CONTROLLERS.make(spec, **options)

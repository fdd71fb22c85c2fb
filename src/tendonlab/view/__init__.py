"""The live lab console in the browser, and the replay of recorded runs, on viser.

* :class:`Console` (:mod:`.console`): a robot and its tracker live, with jog, reach, follow and an
  emergency stop; ``tendonlab view --robot SPEC``.
* :class:`Replay` (:mod:`.replay`): a dataset, a follow run folder or a collect journal on a time
  slider, coloured by error; ``tendonlab view --replay PATH``.
* :class:`ConsoleRobot`, :class:`MotionGate` (:mod:`.guard`): the robot as the console drives it.

The viser modules load on first use (PEP 562): ``import tendonlab.view`` does not import viser
(the optional extra ``tendonlab[view]``). Safety rules: :mod:`.safety` and ``docs/console.md``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from tendonlab._lazy import lazy_names
from tendonlab.view.guard import ConsoleRobot, MotionGate, Stopped
from tendonlab.view.safety import Refused, is_loopback, remote_policy

#: Public names that load on first use -> the module that defines them.
_LAZY = {
    "Console": "tendonlab.view.console",
    "Replay": "tendonlab.view.replay",
    "Recording": "tendonlab.view.recording",
    "load_recording": "tendonlab.view.recording",
}

__all__ = [
    "Console",
    "ConsoleRobot",
    "MotionGate",
    "Recording",
    "Refused",
    "Replay",
    "Stopped",
    "is_loopback",
    "load_recording",
    "remote_policy",
]

__getattr__, __dir__ = lazy_names(__name__, globals(), _LAZY)

if TYPE_CHECKING:  # for type checkers and IDEs: the lazy names, imported eagerly
    from tendonlab.view.console import Console
    from tendonlab.view.recording import Recording, load_recording
    from tendonlab.view.replay import Replay

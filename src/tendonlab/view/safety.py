"""The console's safety rules: who may command, and what a network address means.

* The page is served on 127.0.0.1 unless a host is given. On a loopback address (127.0.0.0/8,
  ``::1``, ``localhost``) only programs on this computer reach it.
* On any other address anyone who can reach the port can move the robot: the console says so
  and the page is read-only unless remote control is allowed explicitly.
* A refused command moves nothing and raises :class:`Refused` (or the rails' or controller's own
  error), whose message the page shows.

Examples
--------
>>> remote_policy("127.0.0.1", False)
(False, '')
>>> remote_policy("0.0.0.0", False)[0]
True
"""

from __future__ import annotations

import ipaddress


class Refused(ValueError):
    """A command the console did not send; the message says why (busy, not in control, read-only).

    Examples
    --------
    >>> from tendonlab.view.guard import MotionGate
    >>> from tendonlab.view.motion import MotionSlot
    >>> slot = MotionSlot(MotionGate())
    >>> slot.begin("follow")
    True
    >>> slot.run("home", lambda: None)
    Traceback (most recent call last):
    ...
    tendonlab.view.safety.Refused: follow is running: wait for it, or pause or stop it first
    """


def is_loopback(host: str) -> bool:
    """Whether ``host`` is a loopback address (127.0.0.0/8, ``::1``) or ``localhost``.

    Examples
    --------
    >>> is_loopback("127.0.0.1"), is_loopback("192.168.1.2")
    (True, False)
    """
    if host.strip().lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False  # a host name: it may resolve to anything


def remote_policy(host: str, allow_remote_control: bool) -> tuple[bool, str]:
    """``(read_only, warning)`` for serving on ``host``: loopback is ``(False, "")``; any other
    address warns that anyone who can reach the port can move the robot, and is read-only
    unless ``allow_remote_control``.

    Examples
    --------
    >>> remote_policy("localhost", False)
    (False, '')
    >>> read_only, warning = remote_policy("0.0.0.0", True)
    >>> read_only, warning.endswith("can move the robot (--allow-remote-control is given)")
    (False, True)
    """
    if is_loopback(host):
        return False, ""
    where = f"WARNING: the console serves {host}, not a loopback address: anyone who can reach this port"
    if allow_remote_control:
        return False, f"{where} can move the robot (--allow-remote-control is given)"
    return True, f"{where} could move the robot, so the page is read-only; pass --allow-remote-control to enable the controls"


def read_only_reason(host: str) -> str:
    """What a read-only page served on ``host`` says when a command is refused.

    Examples
    --------
    >>> read_only_reason("0.0.0.0").split(";")[0]
    'read-only: the console serves 0.0.0.0, a network address, without --allow-remote-control'
    """
    if is_loopback(host):
        return "read-only: this console was started read-only; the page only watches"
    return f"read-only: the console serves {host}, a network address, without --allow-remote-control; the page only watches"

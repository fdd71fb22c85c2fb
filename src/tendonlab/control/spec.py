"""Controller SPEC strings of the CLI: ``KIND`` or ``KIND:ARGUMENT`` (e.g. ``model:PATH``).

Modules add their kinds with :func:`register_controller_kind`; the factory gets the argument and
an options dict (``robot`` may hold the robot the controller will drive).
"""

from __future__ import annotations

from typing import Callable

from tendonlab.control.base import Controller
from tendonlab.robots.spec import SpecError

ControllerFactory = Callable[[str | None, dict], Controller]
_KINDS: dict[str, tuple[ControllerFactory, str]] = {}


def register_controller_kind(kind: str, factory: ControllerFactory, help: str) -> None:
    _KINDS[kind] = (factory, help)


def controller_kinds() -> dict[str, str]:
    _load_builtin_kinds()
    return {kind: help for kind, (_, help) in _KINDS.items()}


def make_controller(spec: str, **options) -> Controller:
    _load_builtin_kinds()
    kind, _, argument = spec.partition(":")
    if kind not in _KINDS:
        known = ", ".join(f"{k} ({h})" for k, h in controller_kinds().items())
        raise SpecError(f"controller SPEC {spec!r}: unknown kind {kind!r}; known kinds: {known}")
    factory, _ = _KINDS[kind]
    return factory(argument or None, options)


#: Modules that register controller kinds when imported (kept lazy: torch loads only when needed).
BUILTIN_KIND_MODULES: list[str] = ["tendonlab.control.rl.controller", "tendonlab.control.analytic"]
#: Kinds named by their factory "module:function", imported on first use.
BUILTIN_KIND_FACTORIES: dict[str, tuple[str, str]] = {
    "model": ("tendonlab.control.learned.controller:model_controller", "learned inverse model: model:PATH.safetensors (option ?refine=K)"),
}


def _load_builtin_kinds() -> None:
    import importlib

    for name in BUILTIN_KIND_MODULES:
        importlib.import_module(name)
    for kind, (target, help) in BUILTIN_KIND_FACTORIES.items():
        if kind not in _KINDS:
            module, _, attr = target.partition(":")
            register_controller_kind(kind, getattr(importlib.import_module(module), attr), help)

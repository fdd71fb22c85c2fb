"""SPEC strings: ``KIND[:ARGUMENT][?key=value&key2=value2]``, one parser and one registry type.

A :class:`Registry` maps each kind to a ``"module:factory"`` string, a one-line help and the
typed options the kind accepts. The factory's module is imported on first use only (like
Gymnasium's entry points), so naming a kind costs nothing until it is built::

    ROBOTS = Registry("robot", (
        Kind("twin", "tendonlab.robots.twin:twin_robot", "data twin of a grid dataset",
             argument=Option("PATH", help="a dataset file"), required=True,
             options=(Option("noise", float, "mm of measurement noise", dest="noise_std"),)),
    ))
    ROBOTS.parse("twin:data.csv?noise=0.1")
    # Spec(kind='twin', argument='data.csv', options={'noise_std': 0.1}, text='twin:data.csv?noise=0.1')

Parsing rules: the kind ends at the first ``:`` or ``?``; the query starts at the first ``?``
after it, so arguments may hold ``:`` themselves (``natnet:10.0.0.5:1510``,
``bench:socket://127.0.0.1:5020``). Query items are ``key=value`` split on ``&``, taken
verbatim (no URL decoding). A :class:`Kind` with ``pass_unknown=True`` leaves the items it does
not declare in the argument, in their order (pyserial's own URL options such as ``logging=``).
Every error is a :class:`~tendonlab.errors.SpecError` that names the SPEC, the bad part, and the
valid kinds or options with their types.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable

from tendonlab.errors import SpecError

__all__ = ["Kind", "Option", "Registry", "Spec", "SpecError", "load_target", "parse_flag"]

_TRUE = ("1", "true", "yes", "on")
_FALSE = ("0", "false", "no", "off")


def parse_flag(value: str) -> bool:
    """``1/true/yes/on`` -> True, ``0/false/no/off`` -> False (any case); else ValueError.

    Examples
    --------
    >>> parse_flag("Yes"), parse_flag("0")
    (True, False)
    >>> parse_flag("maybe")
    Traceback (most recent call last):
    ...
    ValueError: 'maybe' is not one of 1/true/yes/on or 0/false/no/off
    """
    low = value.strip().lower()
    if low in _TRUE:
        return True
    if low in _FALSE:
        return False
    raise ValueError(f"{value!r} is not one of {'/'.join(_TRUE)} or {'/'.join(_FALSE)}")


def _parse_path(value: str) -> Path:
    if not value:
        raise ValueError("empty path")
    return Path(value)


def _parse_text(value: str) -> str:
    if not value:
        raise ValueError("empty value")
    return value


#: The built-in option types: python type -> (converter, name shown in lists, what a value must be).
_TYPES: dict[Any, tuple[Callable[[str], Any], str, str]] = {
    int: (int, "int", "an integer"),
    float: (float, "float", "a number"),
    bool: (parse_flag, "flag", "a flag (1/0, true/false, yes/no; the bare key means 1)"),
    str: (_parse_text, "str", "a non-empty text"),
    Path: (_parse_path, "path", "a file path"),
}


@dataclass(frozen=True)
class Option:
    """One typed ``?key=value`` option of a kind (also used for the kind's argument).

    ``type``: ``int``, ``float``, ``bool`` (a flag), ``str``, ``Path``, or a custom converter
    ``str -> value`` raising ValueError (then give ``metavar`` and ``what``). ``dest``: the
    keyword the factory gets (default ``key``). ``help``: what the option means, with its unit.

    Examples
    --------
    >>> noise = Option("noise", float, "tip noise, mm")
    >>> noise.describe(), noise.convert("0.5")
    ('noise=<float> (tip noise, mm)', 0.5)
    """

    key: str
    type: Any = str
    help: str = ""
    dest: str | None = None
    metavar: str | None = None
    what: str | None = None

    @property
    def name(self) -> str:
        """The keyword the factory receives."""
        return self.dest or self.key

    @property
    def type_name(self) -> str:
        """The type as listed in help and errors: ``int``, ``float``, ``flag``, ``str``, ``path`` or custom."""
        if self.metavar:
            return self.metavar
        return _TYPES[self.type][1] if self.type in _TYPES else getattr(self.type, "__name__", "value")

    @property
    def requirement(self) -> str:
        """What a value must be, for errors (``an integer``, ``MODEL:MARKER, two integers``...)."""
        if self.what:
            return self.what
        return _TYPES[self.type][2] if self.type in _TYPES else f"a valid {self.type_name}"

    def describe(self) -> str:
        """``key=<type> (help)``, one entry of an options list."""
        return f"{self.key}=<{self.type_name}>" + (f" ({self.help})" if self.help else "")

    def convert(self, value: str) -> Any:
        """The typed value of ``value``; ValueError (with a reason for custom types) if invalid."""
        converter = _TYPES[self.type][0] if self.type in _TYPES else self.type
        return converter(value)


@dataclass(frozen=True)
class Kind:
    """One kind of a registry: ``name``, its factory as ``"module:attribute"``, a one-line help.

    ``argument``: what may follow ``KIND:`` (an :class:`Option` whose ``key`` is its metavar,
    e.g. ``PATH``; None: nothing may follow); ``required``: the argument must be given.
    ``options``: the typed ``?key=value`` options. ``pass_unknown``: keep undeclared query
    items in the argument instead of refusing them (for URLs that carry their own options).
    The factory is called ``factory(argument, options)`` (see :meth:`Registry.make`).

    Examples
    --------
    >>> kind = Kind("sim", "tendonlab.robots.spec:sim_robot", "simulated robot", options=(Option("noise", float, "mm"),))
    >>> kind.describe_options()
    'noise=<float> (mm)'
    """

    name: str
    target: str
    help: str
    argument: Option | None = None
    required: bool = False
    options: tuple[Option, ...] = ()
    pass_unknown: bool = False

    def describe_options(self) -> str:
        """The options list of errors and help: ``noise=<float> (mm ...), repeat=<float> (...)``."""
        return ", ".join(o.describe() for o in self.options) or "none"


@dataclass(frozen=True)
class Spec:
    """A parsed SPEC: ``kind``, the typed ``argument`` (None when absent), the typed ``options``
    by their ``dest`` name (only those given), and the SPEC ``text`` as written.

    Examples
    --------
    >>> Spec("sim", "structure1", {"noise": 0.5}, "sim:structure1?noise=0.5").options
    {'noise': 0.5}
    """

    kind: str
    argument: Any = None
    options: dict = field(default_factory=dict)
    text: str = ""


def load_target(target: str) -> Any:
    """Import ``"package.module:attribute"`` and return the attribute (``a.b`` paths allowed).

    Examples
    --------
    >>> load_target("tendonlab.metrics:error_stats").__name__
    'error_stats'
    >>> load_target("tendonlab.metrics")
    Traceback (most recent call last):
    ...
    ValueError: target 'tendonlab.metrics' is not of the form 'module:attribute'
    """
    module_name, sep, attribute = target.partition(":")
    if not sep or not module_name or not attribute:
        raise ValueError(f"target {target!r} is not of the form 'module:attribute'")
    obj: Any = importlib.import_module(module_name)
    for part in attribute.split("."):
        obj = getattr(obj, part)
    return obj


class Registry:
    """The kinds of one family of SPECs (robots, controllers, trackers), resolved lazily.

    ``what`` names the family in errors (``robot`` -> ``robot SPEC 'nope': ...``).

    Examples
    --------
    >>> reg = Registry("robot", [Kind("cc", "tendonlab.robots.spec:cc_robot", "constant-curvature robot",
    ...                                options=(Option("noise", float, "tip noise, mm"),))])
    >>> reg.parse("cc?noise=0.5")
    Spec(kind='cc', argument=None, options={'noise': 0.5}, text='cc?noise=0.5')
    >>> reg.parse("cc?noise=big")
    Traceback (most recent call last):
    ...
    tendonlab.errors.SpecError: robot SPEC 'cc?noise=big': option noise='big' must be a number
    >>> reg.parse("nope")
    Traceback (most recent call last):
    ...
    tendonlab.errors.SpecError: robot SPEC 'nope': unknown kind 'nope'; known kinds: cc (constant-curvature robot)
    """

    def __init__(self, what: str, kinds: Iterable[Kind]) -> None:
        self.what = what
        self._kinds: dict[str, Kind] = {}
        for kind in kinds:
            if kind.name in self._kinds:
                raise ValueError(f"{what} registry: kind {kind.name!r} given twice")
            self._kinds[kind.name] = kind
        self._factories: dict[str, Callable] = {}

    def __contains__(self, name: str) -> bool:
        return name in self._kinds

    def __getitem__(self, name: str) -> Kind:
        return self._kinds[name]

    def kinds(self) -> dict[str, str]:
        """Known kinds and their one-line help, in table order (for ``--help`` texts)."""
        return {name: kind.help for name, kind in self._kinds.items()}

    def describe_kinds(self) -> str:
        """``cc (help), sim (help), ...``: the list of valid kinds in errors."""
        return ", ".join(f"{name} ({kind.help})" for name, kind in self._kinds.items())

    # ------------------------------------------------------------------------- parsing
    def _error(self, text: str, message: str) -> SpecError:
        return SpecError(f"{self.what} SPEC {text!r}: {message}")

    def parse(self, text: str) -> Spec:
        """Parse ``KIND[:ARGUMENT][?key=value&...]`` into a typed :class:`Spec` (see the module docstring)."""
        if not isinstance(text, str):
            raise SpecError(f"{self.what} SPEC must be a string such as {next(iter(self._kinds), 'KIND')!r}, got {text!r}")
        cut = min((i for i in (text.find(":"), text.find("?")) if i >= 0), default=len(text))
        name = text[:cut]
        if name not in self._kinds:
            raise self._error(text, f"unknown kind {name!r}; known kinds: {self.describe_kinds()}")
        kind = self._kinds[name]
        rest = text[cut:]
        if rest.startswith(":"):
            argument_text, _, query = rest[1:].partition("?")
        else:  # "KIND" or "KIND?query"
            argument_text, query = "", rest[1:]
        options, kept = self._parse_query(text, kind, query)
        if kept:
            argument_text += "?" + "&".join(kept)
        return Spec(kind.name, self._parse_argument(text, kind, argument_text), options, text)

    def _parse_argument(self, text: str, kind: Kind, argument_text: str) -> Any:
        arg = kind.argument
        if not argument_text:
            if kind.required:
                assert arg is not None, f"kind {kind.name} requires an argument but declares none"
                about = f", {arg.help}" if arg.help else ""
                raise self._error(text, f"needs {arg.key} after '{kind.name}:'{about}")
            return None
        if arg is None:
            raise self._error(text, f"kind {kind.name!r} takes no argument, got {argument_text!r}")
        try:
            return arg.convert(argument_text)
        except ValueError as exc:
            reason = f": {exc}" if arg.type not in _TYPES and str(exc) else ""
            raise self._error(text, f"argument {argument_text!r} must be {arg.key}, {arg.requirement}{reason}") from None

    def _parse_query(self, text: str, kind: Kind, query: str) -> tuple[dict, list[str]]:
        declared = {o.key: o for o in kind.options}
        options: dict = {}
        kept: list[str] = []
        seen: set[str] = set()
        for item in filter(None, query.split("&")):
            key, sep, value = item.partition("=")
            if key not in declared:
                if kind.pass_unknown:
                    kept.append(item)
                    continue
                raise self._error(text, f"unknown option {key!r}; options of {kind.name}: {kind.describe_options()}")
            if key in seen:
                raise self._error(text, f"option {key!r} given twice")
            seen.add(key)
            option = declared[key]
            if not sep:
                if option.type is not bool:
                    raise self._error(text, f"option {key!r} needs a value: {option.describe()}")
                value = "1"
            try:
                options[option.name] = option.convert(value)
            except ValueError as exc:
                reason = f": {exc}" if option.type not in _TYPES and str(exc) else ""
                raise self._error(text, f"option {key}={value!r} must be {option.requirement}{reason}") from None
        return options, kept

    # ------------------------------------------------------------------------ building
    def factory(self, name: str) -> Callable:
        """The factory of kind ``name``, imported on first use and kept."""
        if name not in self._factories:
            self._factories[name] = load_target(self._kinds[name].target)
        return self._factories[name]

    def make(self, text: str, **options) -> Any:
        """Build what ``text`` names: ``factory(spec.argument, options)``.

        ``options`` holds ``name`` (the SPEC text: the default name of what is built), the
        caller's keyword options (``seed``, ``robot``, ``tracker``...), and the SPEC's typed
        options; a keyword given both ways is an error.
        """
        spec = self.parse(text)
        clash = sorted(set(options) & set(spec.options))
        if clash:
            raise self._error(text, f"option(s) {clash} given both in the SPEC and by the caller")
        return self.factory(spec.kind)(spec.argument, {"name": spec.text, **options, **spec.options})

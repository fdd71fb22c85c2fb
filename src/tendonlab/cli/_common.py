"""The convention every command follows, as helpers: build a command with them and it holds.

- :func:`command_parser` makes the parser: the shared :class:`HelpFormatter`, a description,
  and an epilog of complete example command lines (``tendonlab ...``). Group commands
  (``bench``, ``dataset``, ``train``, ``trajectory``) are made the same way.
- :func:`add_output_option` adds ``--out`` and ``--overwrite``; :func:`refuse_existing` refuses an
  existing output (a file, or a folder that holds files) unless ``--overwrite``. Check every
  output first, before any work.
- :func:`add_json_option` and :func:`report`: a short human summary by default, the full machine
  result as one JSON object with ``--json``.
- :func:`add_progress_option` (``--no-progress``) on anything that can run long.
- :func:`add_data_option`: ``--data FILE`` (and ``--format``) for an input dataset.
- :func:`spec_help`: the help of a SPEC option, with the shell quoting rule.
- :func:`add_config_option` (``--config FILE.toml``) and :func:`run_folder` (``log.txt`` and
  ``config.toml`` in a run folder, the config valid input to ``--config``).

tests/test_cli_conventions.py walks every command's parser and checks these rules.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import sys
import textwrap
from collections.abc import Callable, Iterator
from pathlib import Path

from tendonlab.cli.numbers import SEED
from tendonlab.data.formats import FORMATS
from tendonlab.jsonutil import to_jsonable
from tendonlab.robots.spec import ROBOTS, make_robot
from tendonlab.runfolder import CONFIG_FILE, LOG_FILE, read_config, run_log, write_config

#: How a SPEC with options is written in a shell (``&`` and ``?`` are special there).
QUOTING = "quote a SPEC with ?options in the shell, e.g. {example}"
#: Options that are not settings of a run: never written to a run's config.toml.
NOT_SETTINGS = frozenset({"help", "config", "overwrite", "json", "no_progress", "resume", "repair"})


class OutputExistsError(FileExistsError):
    """An output that exists already, refused without ``--overwrite``."""


class HelpFormatter(argparse.HelpFormatter):
    """The one help formatter: paragraphs of a description are wrapped, indented lines (the
    epilog's examples) are kept as written, and an option's help gets ``(default: X)`` unless it
    says its default itself or has none worth saying (None, False, a count)."""

    def _fill_text(self, text: str, width: int, indent: str) -> str:
        out = []
        for para in text.split("\n\n"):
            if any(line.startswith(" ") for line in para.splitlines()):
                out.append("\n".join(indent + line for line in para.splitlines()))
            else:
                out.append(textwrap.fill(" ".join(para.split()), width, initial_indent=indent, subsequent_indent=indent))
        return "\n\n".join(out)

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if ("default" in text or not action.option_strings or isinstance(action, argparse._CountAction)
                or any(action.default is v for v in (None, False, argparse.SUPPRESS))):
            return text
        return f"{text} (default: %(default)s)"


def command_parser(sub, name: str, *, help: str, description: str, examples: list[str], **kwargs) -> argparse.ArgumentParser:
    """Add the command ``name`` to ``sub`` (an argparse subparsers object) with the shared
    :class:`HelpFormatter`, ``description`` and an epilog listing ``examples`` (complete command
    lines starting with ``tendonlab``). Returns its parser.

    Example::

        p = command_parser(sub, "calibrate", help="fit the model to a dataset", description="...",
                           examples=["tendonlab calibrate --data measured.csv --out cal.json"])
    """
    epilog = "examples:\n" + "\n".join(f"  {line}" for line in examples)
    parser = sub.add_parser(name, help=help, description=description, epilog=epilog, formatter_class=HelpFormatter, **kwargs)
    parent = getattr(sub, "_tendonlab_command", "")
    parser.set_defaults(_command=f"{parent} {name}".strip())
    return parser


def subcommands(parser: argparse.ArgumentParser, dest: str, metavar: str = "SUBCOMMAND", *, required: bool = True):
    """The subparsers object of a group command (``bench``, ``dataset`` ...): required (unless the
    group runs on its own, like ``workspace``), and remembering the group's name for
    :func:`command_parser`."""
    inner = parser.add_subparsers(dest=dest, metavar=metavar)
    inner.required = required
    inner._tendonlab_command = parser.get_default("_command") or ""
    return inner


# ------------------------------------------------------------------------------ outputs
def add_output_option(parser: argparse.ArgumentParser, *, metavar: str = "FILE", help: str, required: bool = True,
                      default: str | None = None) -> None:
    """``--out METAVAR`` (``help`` says what is written) and ``--overwrite``. ``required=False``
    with a ``default`` folder for commands that have one (``reproduce``)."""
    parser.add_argument("--out", metavar=metavar, required=required and default is None, default=default, help=help)
    add_overwrite_option(parser)


def add_overwrite_option(parser: argparse.ArgumentParser) -> None:
    """``--overwrite``: replace the command's existing outputs (every output it writes)."""
    parser.add_argument("--overwrite", action="store_true", help="replace existing outputs instead of refusing them")


def refuse_existing(path, overwrite: bool, *, option: str = "--out", other: str = "") -> Path | None:
    """Refuse the output ``path`` (None: no output) if it exists (a file) or holds files (a
    folder; only the ``log.txt`` and ``config.toml`` of a run that stopped before writing
    anything do not count), unless ``overwrite``; the error names ``option``, the path and
    ``--overwrite`` (and ``other``, another way out, e.g. ``"--resume to merge into it"``).
    Returns the path.

    Example: ``out = refuse_existing(args.out, args.overwrite)`` first thing in a command.
    """
    if path is None:
        return None
    path = Path(path)
    if overwrite:
        return path
    if path.is_dir():
        held = sorted(p.name for p in path.iterdir() if p.name not in (LOG_FILE, CONFIG_FILE))
        if held:
            shown = ", ".join(held[:4]) + (", ..." if len(held) > 4 else "")
            raise OutputExistsError(f"{option} {path}: the folder holds files already ({shown}); "
                                    f"pass --overwrite to replace them{', ' + other if other else ''}, or choose another folder")
    elif path.exists():
        raise OutputExistsError(f"{option} {path}: exists already; pass --overwrite to replace it")
    return path


# ------------------------------------------------------------------------------- results
def add_json_option(parser: argparse.ArgumentParser) -> None:
    """``--json``: print the full result as one JSON object instead of the summary."""
    parser.add_argument("--json", action="store_true", help="print the full result as one JSON object instead of a summary")


def print_json(obj) -> None:
    """Print ``obj`` as indented JSON (numpy values and paths converted)."""
    json.dump(obj, sys.stdout, indent=2, default=to_jsonable)
    sys.stdout.write("\n")


def report(result, args: argparse.Namespace, summary: str | Callable[[object], str]) -> int:
    """Print ``result`` as JSON with ``--json``, else the short ``summary`` (text, or a function
    of the result giving it); returns 0, the command's exit code.

    Example: ``return report(result, args, lambda r: f"wrote {r['rows']} rows to {r['out']}")``.
    """
    if getattr(args, "json", False):
        print_json(result)
    else:
        print(summary(result) if callable(summary) else summary)
    return 0


def mm(value) -> str:
    """A length in mm as the summaries print it: ``"0.412 mm"``."""
    return f"{float(value):.3f} mm"


def add_progress_option(parser: argparse.ArgumentParser) -> None:
    """``--no-progress``: no progress bar or progress lines."""
    parser.add_argument("--no-progress", action="store_true", help="show no progress bar or progress lines")


# -------------------------------------------------------------------------------- inputs
def add_data_option(parser: argparse.ArgumentParser, *, required: bool = True, help: str | None = None) -> None:
    """``--data FILE`` (an input dataset) and ``--format`` (its format; default from the file)."""
    parser.add_argument("--data", required=required, metavar="FILE", default=None,
                        help=help or "dataset file (.parquet, .csv, ARM-Lab .csv/.txt)")
    parser.add_argument("--format", choices=FORMATS, default=None, help="format of --data (default: from the file)")


def spec_help(text: str, example: str = "'KIND:ARG?a=1&b=2'") -> str:
    """The help of a SPEC option: ``text`` and the shell quoting rule (:data:`QUOTING`) with
    ``example``, e.g. ``spec_help("robot to drive", "'twin:d.csv?noise=0.05&repeat=3'")``."""
    return f"{text}; {QUOTING.format(example=example)}"


def add_robot_options(parser: argparse.ArgumentParser, *, required: bool = True, default: str | None = None,
                      seed_help: str = "seed of the robot's simulated non-idealities") -> None:
    """``--robot SPEC``, ``--seed`` and ``--tracker SPEC`` (for a bench robot)."""
    kinds = "; ".join(f"{k}: {h}" for k, h in ROBOTS.kinds().items())
    parser.add_argument("--robot", required=required and default is None, default=default, metavar="SPEC",
                        help=spec_help(f"robot to drive ({kinds})", "'twin:data.csv?noise=0.05&repeat=3'"))
    parser.add_argument("--seed", type=SEED, default=0, help=seed_help)
    parser.add_argument("--tracker", metavar="SPEC", default=None,
                        help=spec_help("motion-capture tracker for a bench robot, e.g. natnet:127.0.0.1",
                                       "'natnet:127.0.0.1?timeout=2'"))


def robot_from_args(args: argparse.Namespace):
    """The robot of ``--robot`` (with ``--seed`` and ``--tracker``)."""
    options = {"seed": args.seed}
    if getattr(args, "tracker", None):
        options["tracker"] = args.tracker
    return make_robot(args.robot, **options)


# --------------------------------------------------------------------- config files, runs
def add_config_option(parser: argparse.ArgumentParser) -> None:
    """``--config FILE.toml``: options from a TOML file (a run's ``config.toml`` or one written
    by hand, keys the flag names without dashes); flags on the command line win."""
    parser.add_argument("--config", metavar="FILE.toml", default=None,
                        help="read options from this TOML file (keys: the flag names without dashes, e.g. val-fraction = 0.2; "
                             "a run's config.toml works); flags given here win")
    parser.set_defaults(_config_parser=parser)


def _option_actions(parser: argparse.ArgumentParser) -> dict[str, argparse.Action]:
    """Flag name without dashes -> action, for the options a config may set."""
    found = {}
    for action in parser._actions:
        longs = [s for s in action.option_strings if s.startswith("--")]
        if longs and action.dest not in NOT_SETTINGS and not action.dest.startswith("_"):
            found[longs[0][2:]] = action
    return found


def _config_value(action: argparse.Action, key: str, value, where: str):
    if isinstance(action, (argparse._StoreTrueAction, argparse._StoreFalseAction)):
        if not isinstance(value, bool):
            raise ValueError(f"{where}: {key} = {value!r}: must be true or false")
        return value
    if isinstance(value, dict):
        raise ValueError(f"{where}: {key}: a table, expected a value")
    many = action.nargs not in (None, "?")
    if many != isinstance(value, list):
        raise ValueError(f"{where}: {key} = {value!r}: expected {'a list' if many else 'one value'}")
    items = value if many else [value]
    out = []
    for item in items:
        if isinstance(item, bool):
            raise ValueError(f"{where}: {key} = {item!r}: not a flag")
        if action.type is not None:
            try:
                item = action.type(str(item))
            except argparse.ArgumentTypeError as exc:
                raise ValueError(f"{where}: {key} = {item!r}: {exc}") from None
            except (TypeError, ValueError):
                raise ValueError(f"{where}: {key} = {item!r}: not a value of type {getattr(action.type, '__name__', action.type)}") from None
        if action.choices is not None and item not in action.choices:
            raise ValueError(f"{where}: {key} = {item!r}: choose from {', '.join(map(str, action.choices))}")
        out.append(item)
    return out if many else out[0]


def walk_parsers(parser: argparse.ArgumentParser, path: tuple[str, ...] = ()) -> Iterator[tuple[tuple[str, ...], argparse.ArgumentParser]]:
    """``(command path, parser)`` for ``parser`` and every parser below it (``("train", "rl")``)."""
    yield path, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from walk_parsers(sub, (*path, name))


def parse_command_line(root: argparse.ArgumentParser, argv: list[str]) -> argparse.Namespace:
    """Parse ``argv``; with ``--config FILE`` the required options may come from the file, so the
    command line is first parsed without requiring them, then again with the file's options as
    defaults (:func:`apply_config`; its errors are ValueErrors)."""
    if not any(a == "--config" or a.startswith("--config=") for a in argv):
        return root.parse_args(argv)
    relaxed = [a for _, p in walk_parsers(root) for a in p._actions if a.required and a.option_strings]
    for action in relaxed:
        action.required = False
    try:
        args = root.parse_args(argv)
    finally:
        for action in relaxed:
            action.required = True
    if getattr(args, "config", None):
        return apply_config(root, argv, args)
    return root.parse_args(argv)


def apply_config(root: argparse.ArgumentParser, argv: list[str], args: argparse.Namespace) -> argparse.Namespace:
    """Parse ``argv`` again with the options of ``args.config`` as the command's defaults, so that
    flags on the command line win over the file. Refuses unknown keys, values of the wrong kind,
    and a file written by another command."""
    parser = args._config_parser
    where = f"--config {args.config}"
    command, values = read_config(args.config)
    if command is not None and command != args._command:
        raise ValueError(f"{where}: written for `tendonlab {command}`, not `tendonlab {args._command}`")
    actions = _option_actions(parser)
    defaults = {}
    for key, value in values.items():
        action = actions.get(key) or actions.get(key.replace("_", "-"))
        if action is None:
            raise ValueError(f"{where}: unknown option {key!r} for `tendonlab {args._command}` (known: {', '.join(sorted(actions))})")
        defaults[action.dest] = _config_value(action, key, value, where)
        action.required = False
    parser.set_defaults(**defaults)
    return root.parse_args(argv)


def config_options(args: argparse.Namespace) -> dict:
    """The command's settings as a config file holds them: flag name without dashes -> value."""
    parser = getattr(args, "_config_parser", None)
    if parser is None:
        return {k: v for k, v in vars(args).items() if not k.startswith("_") and k not in NOT_SETTINGS and not callable(v)}
    return {key: getattr(args, action.dest) for key, action in _option_actions(parser).items()}


#: Level of a run's log.txt (set by ``tendonlab -v``/``-q``: INFO unless DEBUG was asked).
RUN_LOG_LEVEL = [logging.INFO]


def refuse_another_run(folder: Path, command: str) -> None:
    """Refuse ``folder`` as the run folder of ``command`` if it holds the record of another
    command's run (its ``config.toml``), whatever ``--overwrite`` says: a ``collect`` and a
    ``train supervised`` of ``few.parquet`` and ``few.safetensors`` would share ``few.run`` by
    default, and the second would replace the first's log and configuration."""
    config = folder / CONFIG_FILE
    if not config.is_file():
        return
    try:
        other, _ = read_config(config)
    except ValueError:
        other = None
    if other is not None and other != command:
        raise OutputExistsError(f"run folder {folder}: holds the record of a `tendonlab {other}` run; "
                                f"give this `tendonlab {command}` run another folder (--run-dir DIR where the command has it, "
                                "or another --out name)")


def _same_run(folder: Path, command: str, options: dict) -> bool:
    """Whether ``folder``'s config.toml is that of ``command`` writing the same ``out``."""
    try:
        other, recorded = read_config(folder / CONFIG_FILE)
    except ValueError:
        return False
    return other == command and str(recorded.get("out")) == str(options.get("out"))


@contextlib.contextmanager
def run_folder(args: argparse.Namespace, folder, *, append: bool = False) -> Iterator[dict]:
    """``with run_folder(args, folder) as settings:`` the run writes ``folder/log.txt`` (every
    log record of the run) and ``folder/config.toml`` (the command's options, valid input to
    ``--config``, and the versions and git revision); put what the run resolved into the yielded
    dict ``settings`` and config.toml is written again with it at the end. ``append``: add to
    the log of an earlier run (a resumed collection) instead of starting it anew. A folder that
    holds another run's log or config is refused unless ``append``, ``--overwrite`` or ``--resume``;
    the same command into the same output again (a run that stopped early) adds to its log.

    Example::

        with run_folder(args, out) as settings:
            result = follow(...)
            settings["controller"] = controller.name
    """
    folder = Path(folder)
    refuse_another_run(folder, args._command)
    options = config_options(args)
    earlier = [name for name in (CONFIG_FILE, LOG_FILE) if (folder / name).exists()]
    if earlier and not (append or getattr(args, "overwrite", False) or getattr(args, "resume", False)):
        if not _same_run(folder, args._command, options):
            # Another run's record (d.csv's and d.parquet's collects share d.run; a --run-dir of one's
            # own): never cut its log or replace its config without being told.
            raise OutputExistsError(f"run folder {folder}: holds {' and '.join(earlier)} of an earlier run; pass --overwrite "
                                    "to replace them, or give this run another folder (--run-dir DIR where the command has "
                                    "it, or another --out name)")
        append = True  # the same command into the same output again (it stopped before its results): its log goes on
    write_config(folder, args._command, options)
    settings: dict = {}
    with run_log(folder, level=RUN_LOG_LEVEL[0], append=append):
        yield settings
    if settings:
        write_config(folder, args._command, options, settings=settings)


"""The ``tendonlab`` command: thin commands over the library.

Each module of :data:`COMMANDS` defines ``register(subparsers)`` that adds its command there;
the command's function gets the parsed arguments and returns an exit code. Known errors (bad
input, unknown SPEC, a robot fault, an output that exists) print one line and exit with 2 (set
``TENDONLAB_DEBUG=1`` for the traceback); a broken pipe (``tendonlab ... | head``) exits quietly
with 141. The conventions every command follows are in :mod:`tendonlab.cli._common`.
``-v``/``-q``/``--log-level`` set what of the ``tendonlab`` loggers reaches stderr.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys

from tendonlab._version import __version__
from tendonlab.cli import (
    bench,
    calibrate,
    collect,
    dataset,
    follow,
    forward,
    predict,
    repeatability,
    reproduce,
    train,
    trajectory,
    twin,
    view,
    workspace,
)
from tendonlab.cli._common import RUN_LOG_LEVEL, HelpFormatter, parse_command_line
from tendonlab.extras import missing_extra_message
from tendonlab.progress import NOTE

#: The command modules, in the order ``tendonlab --help`` lists them.
COMMANDS = (bench, calibrate, collect, dataset, follow, forward, predict, repeatability, reproduce, train, trajectory, twin, view, workspace)

#: Log levels of ``--log-level`` (NOTE: progress lines and notices, the default).
LEVELS = {"DEBUG": logging.DEBUG, "INFO": logging.INFO, "NOTE": NOTE, "WARNING": logging.WARNING, "ERROR": logging.ERROR}
_console: list[logging.Handler] = []  # the handler the last main() installed


class _Stderr(logging.StreamHandler):
    """A stream handler on whatever ``sys.stderr`` is when a record is written."""

    @property
    def stream(self):
        return sys.stderr

    @stream.setter
    def stream(self, value) -> None:
        pass


class _ConsoleFormat(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        message = record.getMessage()
        if record.levelno == NOTE:
            return message
        return f"{record.levelname.lower()}: {record.name}: {message}"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="tendonlab",
        description=(
            "Toolkit for cable-driven continuum robots: models, simulated / data-twin / bench "
            "robots, datasets, learned controllers, and the thesis's experiments. Units: mm, rad, s."
            "\n\nEvery command prints a short summary (--json: the full result as JSON), refuses to replace an "
            "existing output without --overwrite, and has --help with examples."
        ),
        epilog="examples:\n  tendonlab reproduce --quick --out reproduce\n  tendonlab -v collect --robot sim:structure1 --step 1 --out d.parquet",
        formatter_class=HelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"tendonlab {__version__}")
    parser.add_argument("-v", "--verbose", action="count", default=0,
                        help="show more of the log on stderr: -v INFO (bench resends, reconnects, training milestones), -vv DEBUG")
    parser.add_argument("-q", "--quiet", action="count", default=0, help="show less: -q warnings and errors only, -qq errors only")
    parser.add_argument("--log-level", choices=list(LEVELS), default=None,
                        help="log level on stderr, instead of -v/-q (default NOTE: progress lines, notices, warnings)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for module in COMMANDS:
        module.register(sub)
    return parser


def console_level(args: argparse.Namespace) -> int:
    """The stderr log level that ``-v``/``-q``/``--log-level`` ask for (default NOTE)."""
    if args.log_level:
        return LEVELS[args.log_level]
    ladder = [logging.DEBUG, logging.INFO, NOTE, logging.WARNING, logging.ERROR]
    return ladder[min(max(2 + args.quiet - args.verbose, 0), len(ladder) - 1)]


def configure_logging(level: int) -> None:
    """Show the ``tendonlab`` loggers' records at ``level`` and above on stderr (replacing the
    handler an earlier call installed); run folders log at INFO (DEBUG when asked)."""
    logger = logging.getLogger("tendonlab")
    for handler in _console:
        logger.removeHandler(handler)
    _console.clear()
    handler = _Stderr()
    handler.setLevel(level)
    handler.setFormatter(_ConsoleFormat())
    logger.addHandler(handler)
    _console.append(handler)
    logger.setLevel(min(level, logging.INFO))
    RUN_LOG_LEVEL[0] = min(level, logging.INFO)


def _quiet_stdout() -> None:
    """After a broken pipe (``tendonlab ... | head``): send what is left of stdout nowhere."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError, AttributeError):  # stdout without a file descriptor (captured in tests)
        pass


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser()
    try:
        args = parse_command_line(parser, argv)
    except ValueError as exc:  # a bad --config file
        print(f"tendonlab: error: {exc}", file=sys.stderr)
        return 2
    configure_logging(console_level(args))
    name = getattr(args, "_command", args.command)
    try:
        return int(args.func(args) or 0)
    except BrokenPipeError:
        _quiet_stdout()  # the reader stopped reading: not an error of ours
        return 141
    except ImportError as exc:  # a module of an optional extra that is not installed: name the extra
        message = missing_extra_message(exc, f"tendonlab {name}")
        if message is None or os.environ.get("TENDONLAB_DEBUG"):
            raise
        print(f"tendonlab {name}: error: {message}", file=sys.stderr)
        return 2
    except (ValueError, RuntimeError, OSError) as exc:
        if os.environ.get("TENDONLAB_DEBUG"):
            raise
        # ValueError covers DatasetError, RailError, SpecError, WorkspaceError; RuntimeError
        # covers RobotError. The message names the thing and the limit; a traceback adds nothing.
        print(f"tendonlab {name}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"tendonlab {name}: interrupted", file=sys.stderr)
        return 130

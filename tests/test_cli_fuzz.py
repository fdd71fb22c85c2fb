"""Every command, fed what users and scripts get wrong: NaN, infinities, negatives, numbers too
large for any type, text for numbers, folders and ``/dev/zero`` for files, files that are not
there. Each run must end in a clear tendonlab error (exit status 1 or 2, a one-line message) or
a correct result, never a traceback and never past a time bound."""

from __future__ import annotations

import argparse
import signal

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tendonlab.cli import build_parser, main

#: Commands that serve until stopped or need the internet: their options are fuzzed by parsing only.
SERVING = {("bench", "serve"), ("view",), ("dataset", "download")}
#: Options left out: they ask for more output, not other input.
QUIET = {"--help", "--json", "--no-progress", "--overwrite", "--resume", "-v", "-q"}
#: Seconds one command may take on bad input before the test calls it stuck.
BOUND_S = 120


def _commands():
    out = []

    def walk(parser, path):
        subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
        if not subs:
            options = [a for a in parser._actions if a.option_strings and not set(a.option_strings) & QUIET
                       and a.nargs != 0 and not isinstance(a, argparse._HelpAction)]
            out.append((path, options))
        for action in subs:
            for name, sub in action.choices.items():
                walk(sub, (*path, name))

    walk(build_parser(), ())
    return out


COMMANDS = _commands()


def _bad_values(tmp):
    return ["nan", "inf", "-inf", "-5", "1e999", "99999999999999999999", "ten", "", str(tmp), "/dev/zero",
            str(tmp / "missing.csv"), "cc:/dev/zero", "bench:socket://127.0.0.1:1?ack_timeout=nan"]


class _Stuck(Exception):
    pass


def _alarm(*_):
    raise _Stuck()


@pytest.mark.parametrize("path, options", COMMANDS, ids=[" ".join(p) for p, _ in COMMANDS])
def test_bad_input_ends_in_a_clear_error_never_a_traceback(path, options, tmp_path_factory, capsys):
    tmp = tmp_path_factory.mktemp("fuzz")
    values = _bad_values(tmp)
    serving = path in SERVING

    @settings(max_examples=12, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True, database=None)
    @given(st.data())
    def run(data):
        chosen = data.draw(st.lists(st.sampled_from(options), min_size=1, max_size=3, unique_by=lambda a: a.dest)) if options else []
        required = [a for a in options if a.required and a not in chosen]
        argv = list(path)
        for action in [*chosen, *required]:
            count = action.nargs if isinstance(action.nargs, int) else 1
            argv += [action.option_strings[0], *(data.draw(st.sampled_from(values)) for _ in range(count))]
        if serving:  # parse only: a usage error, or options that parse
            try:
                build_parser().parse_args(argv)
            except SystemExit as exc:
                assert exc.code == 2
            capsys.readouterr()
            return
        previous = signal.signal(signal.SIGALRM, _alarm)
        signal.alarm(BOUND_S)
        try:
            code = main(argv)
        except SystemExit as exc:
            code = exc.code
        except _Stuck:
            pytest.fail(f"tendonlab {' '.join(argv)}: still running after {BOUND_S} s")
        finally:
            signal.alarm(0)
            signal.signal(signal.SIGALRM, previous)
        err = capsys.readouterr().err
        assert "Traceback" not in err, f"tendonlab {' '.join(argv)}:\n{err}"
        assert code in (0, 1, 2), f"tendonlab {' '.join(argv)} exited {code}:\n{err}"
        if code:
            assert err.strip(), f"tendonlab {' '.join(argv)} exited {code} without saying why"

    run()

"""One error base: every error class of the two packages is a
CompanionError; only those (and a path that is not there) become one line
and exit 2; a bug keeps its traceback, and under -v so does a user's error."""
from __future__ import annotations

import importlib
import inspect
import pkgutil
import subprocess
import sys

import pytest

import companion
import sitl
from companion.app.cli_util import run_main
from companion.errors import CompanionError, UsageError
from sitl_harness import ROOT


def _modules():
    for pkg in (companion, sitl):
        for info in pkgutil.walk_packages(pkg.__path__, pkg.__name__ + "."):
            yield importlib.import_module(info.name)


def test_every_error_class_of_the_packages_is_a_companion_error():
    errors = {f"{m.__name__}.{name}": cls for m in _modules() for name, cls in inspect.getmembers(m, inspect.isclass)
              if issubclass(cls, Exception) and cls.__module__ == m.__name__}
    assert len(errors) >= 12, sorted(errors)
    assert [name for name, cls in errors.items() if not issubclass(cls, CompanionError)] == []


def test_a_users_error_is_one_line_and_a_bug_keeps_its_traceback(capsys):
    def bad_input():
        raise UsageError("--agents: expected whole numbers, got 'x'")
    assert run_main("prog", bad_input) == 2
    assert capsys.readouterr().err == "prog: error: --agents: expected whole numbers, got 'x'\n"
    with pytest.raises(UsageError):                      # -v: the traceback, to see where it came from
        run_main("prog", bad_input, verbose=True)

    def bug():
        return {}["missing"]                             # a KeyError is a bug, not bad input
    with pytest.raises(KeyError):
        run_main("prog", bug)
    with pytest.raises(ZeroDivisionError):
        run_main("prog", lambda: 1 / 0)


@pytest.mark.parametrize("verbose", [False, True])
def test_the_command_line_says_one_line_or_under_v_shows_where(verbose):
    argv = [sys.executable, "-m", "companion.cli", *(["-v"] if verbose else []), "bench", "--agents", "2,x"]
    r = subprocess.run(argv, cwd=ROOT, capture_output=True, text=True, timeout=120)
    if verbose:
        assert r.returncode == 1 and "Traceback" in r.stderr and "UsageError" in r.stderr, r.stderr
    else:
        assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
        assert r.stderr.strip() == "companion: error: --agents: expected comma-separated integers, got '2,x'"

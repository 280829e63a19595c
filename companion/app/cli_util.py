"""Shared command-line plumbing: logging setup and turning the errors a user
can fix (CompanionError, and a path that is not there or not a file) into
one clear line and exit code 2; anything else is a bug and keeps its
traceback, and under -v so do those."""
from __future__ import annotations

import argparse
import logging
import math
import sys
from typing import Callable

from ..errors import CompanionError

# a path given that is not there, or not what it should be: the user's to fix (the message names it)
PATH_ERRORS = (FileNotFoundError, FileExistsError, NotADirectoryError, PermissionError, IsADirectoryError)
USER_ERRORS = (CompanionError,) + PATH_ERRORS


def _number(text: str, ok, what: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
    if not math.isfinite(x) or not ok(x):
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}")
    return x


def positive_float(text: str) -> float:
    """argparse type: a finite number > 0 (NaN and inf refused)."""
    return _number(text, lambda x: x > 0, "a finite number > 0")


def nonnegative_float(text: str) -> float:
    """argparse type: a finite number >= 0."""
    return _number(text, lambda x: x >= 0, "a finite number >= 0")


def compass_degrees(text: str) -> float:
    """argparse type: a direction in degrees, 0 to 360."""
    return _number(text, lambda x: 0 <= x <= 360, "degrees from 0 to 360")


def fraction(text: str) -> float:
    """argparse type: a finite number in [0, 1]."""
    return _number(text, lambda x: 0 <= x <= 1, "a number from 0 to 1")


def _whole(text: str, lo: int, hi: float, what: str) -> int:
    try:
        n = int(text)
    except ValueError:
        n = None
    if n is None or not lo <= n <= hi:
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}")
    return n


def nonnegative_int(text: str) -> int:
    """argparse type: a whole number >= 0."""
    return _whole(text, 0, math.inf, "a whole number >= 0")


def positive_int(text: str) -> int:
    """argparse type: a whole number >= 1."""
    return _whole(text, 1, math.inf, "a whole number >= 1")


def aircraft_ids(text: str) -> tuple[str, ...]:
    """argparse type: aircraft ids, comma-separated (A2,A3,A4)."""
    ids = tuple(x.strip() for x in text.split(","))
    if not all(ids):
        raise argparse.ArgumentTypeError(f"expected aircraft ids separated by commas (A2,A3,A4), got {text!r}")
    return ids


def port_number(text: str) -> int:
    """argparse type: a UDP or TCP port, 1..65535."""
    return _whole(text, 1, 65535, "a port number 1..65535")


def seconds_upto(limit: float) -> Callable[[str], float]:
    """argparse type: a duration from 0 to `limit` seconds."""
    return lambda text: _number(text, lambda x: 0 <= x <= limit, f"seconds from 0 to {limit:g}")


def _message(exc: BaseException) -> str:
    if isinstance(exc, KeyError) and exc.args:       # (a KeyError's str() quotes its message)
        return str(exc.args[0])
    if isinstance(exc, FileExistsError) and exc.filename is not None:     # mkdir over a file
        return f"{exc.filename}: is a file, expected a folder"
    if isinstance(exc, NotADirectoryError) and exc.filename is not None:
        return f"{exc.filename}: part of this path is a file, expected a folder"
    if isinstance(exc, OSError) and exc.filename is not None and exc.strerror:
        # the path first, as the other messages have it (FileExistsError: a file where a folder is needed)
        return f"{exc.filename}: {exc.strerror.lower()}"
    return str(exc)


def setup_logging(verbose: bool) -> None:
    logging.basicConfig(level=logging.DEBUG if verbose else logging.INFO,
                        format="%(levelname)s %(name)s: %(message)s")


def run_main(prog: str, main: Callable[[], int], verbose: bool = False) -> int:
    try:
        return main()
    except BrokenPipeError:        # output piped into `head` and closed: not an error
        sys.stderr.close()
        return 0
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130
    except USER_ERRORS as exc:
        if verbose:
            raise
        print(f"{prog}: error: {_message(exc)}", file=sys.stderr)
        return 2

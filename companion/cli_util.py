"""Shared command-line plumbing: logging setup and turning expected errors
into one clear line and exit code 2 (never a traceback for bad input)."""
from __future__ import annotations

import logging
import sys
from typing import Callable

from .config import ConfigError
from .sorts.costmap import CostMapError
from .sorts.social_model import SocialModelError
from .trajair import TrajAirError

USER_ERRORS = (ConfigError, CostMapError, TrajAirError, SocialModelError, ValueError, KeyError,
               FileNotFoundError,
               PermissionError, IsADirectoryError)


def setup_logging(verbose: bool) -> None:
    logging.basicConfig(level=logging.DEBUG if verbose else logging.INFO,
                        format="%(levelname)s %(name)s: %(message)s")


def run_main(prog: str, main: Callable[[], int], extra_errors: tuple = ()) -> int:
    try:
        return main()
    except BrokenPipeError:        # output piped into `head` and closed: not an error
        sys.stderr.close()
        return 0
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130
    except USER_ERRORS + tuple(extra_errors) as exc:
        msg = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
        print(f"{prog}: error: {msg}", file=sys.stderr)
        return 2

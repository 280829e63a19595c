"""The one base of the errors a user can fix: bad input, a file that is not
there or not what it should be, a link that cannot be opened. The command
lines turn these (and only these) into one line and exit code 2; anything
else is a bug and shows its traceback, as these do too under -v."""
from __future__ import annotations


class CompanionError(Exception):
    """Something the user gave or the machine holds is wrong; the message
    names what."""


class UsageError(CompanionError, ValueError):
    """A command line whose values do not hold together (the checks argparse
    cannot make)."""

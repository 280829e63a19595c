"""The SITL's user errors: under CompanionError, so one command-line rule
covers both packages."""
from __future__ import annotations

from companion.errors import CompanionError


class SitlError(CompanionError):
    """A scenario, model, firmware or run folder that cannot be flown as given."""

"""The real ArduPlane SITL in the tests: its path from ARDUPLANE_SITL (.ci/run
sets it to ../shared/ardupilot/arduplane when that file exists); without it
the tests that need it are skipped and say why."""
from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest

BINARY = os.environ.get("ARDUPLANE_SITL", "")
HAVE_FIRMWARE = bool(BINARY) and Path(BINARY).is_file() and os.access(BINARY, os.X_OK)
needs_firmware = pytest.mark.skipif(
    not HAVE_FIRMWARE, reason="no ArduPlane SITL: set ARDUPLANE_SITL to ArduPilot's build/sitl/bin/arduplane"
    + (f" ({BINARY!r} is not an executable file)" if BINARY else ""))


def firmware_processes(marker: str) -> list[str]:
    """Command lines of running ArduPlane SITL processes whose arguments hold
    `marker` (a test's temporary folder): none may be left after a test."""
    out = subprocess.run(["ps", "-eo", "pid,args"], capture_output=True, text=True).stdout
    return [line.strip() for line in out.splitlines() if "arduplane" in line and marker in line
            and "ps -eo" not in line]

"""The real ArduPlane SITL in the tests: its path from ARDUPLANE_SITL (.ci/run
sets it to ../shared/ardupilot/arduplane when that file exists); without it
the tests that need it are skipped and say why."""
from __future__ import annotations

import os
from pathlib import Path

import pytest

BINARY = os.environ.get("ARDUPLANE_SITL", "")
HAVE_FIRMWARE = bool(BINARY) and Path(BINARY).is_file() and os.access(BINARY, os.X_OK)
needs_firmware = pytest.mark.skipif(
    not HAVE_FIRMWARE, reason="no ArduPlane SITL: set ARDUPLANE_SITL to ArduPilot's build/sitl/bin/arduplane"
    + (f" ({BINARY!r} is not an executable file)" if BINARY else ""))


def firmware_processes(marker: str) -> list[str]:
    """Command lines of running ArduPlane SITL processes that run in a folder
    under `marker` (a test's temporary folder: the firmware runs in a scratch
    folder there) or name it in their arguments: none may be left after a test."""
    found = []
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            args = (proc / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace").strip()
            cwd = os.readlink(proc / "cwd")
        except OSError:                      # gone meanwhile, or not ours to read
            continue
        if args.split(" ")[0].endswith("arduplane") and (cwd.startswith(marker) or marker in args):
            found.append(f"{proc.name} {args} (in {cwd})")
    return found

"""Running the companion as a systemd service on the companion computer.

`companion install-service` writes the unit: `companion run` started after
the network, restarted on failure (a crash, or the watchdog), its output in
the journal. `companion run` speaks systemd's notify protocol when started
by it (NOTIFY_SOCKET set): READY=1 once the link is open and the planner
is built, WATCHDOG=1 from the loop that does the work (a planner stuck past
`WatchdogSec` gets the process restarted), STATUS= with its state, and
STOPPING=1. Outside systemd it says nothing.
"""
from __future__ import annotations

import getpass
import math
import os
import pwd
import re
import shlex
import shutil
import sys
from pathlib import Path

import sdnotify

from ..errors import UsageError

UNIT_NAME = "sorts-companion"
WATCHDOG_S = 10.0               # WatchdogSec: the loop pings at least every WATCHDOG_S / 4


class Notifier:
    """systemd's notify protocol, rate-limited watchdog pings."""

    def __init__(self, clock):
        self.clock = clock
        self.enabled = bool(os.environ.get("NOTIFY_SOCKET"))
        self._sd = sdnotify.SystemdNotifier() if self.enabled else None
        usec = os.environ.get("WATCHDOG_USEC")
        self.ping_every_s = (int(usec) / 1e6 / 4) if usec and usec.isdigit() and int(usec) > 0 else 1.0
        self._last_ping = -math.inf
        self._status = None

    def _send(self, text: str) -> None:
        if self._sd is not None:
            self._sd.notify(text)

    def ready(self, status: str) -> None:
        self._status = status
        self._send(f"READY=1\nSTATUS={status}")

    def status(self, text: str) -> None:
        if text != self._status:
            self._status = text
            self._send(f"STATUS={text}")

    def alive(self) -> None:
        now = self.clock()
        if now - self._last_ping >= self.ping_every_s:
            self._last_ping = now
            self._send("WATCHDOG=1")

    def stopping(self) -> None:
        self._send("STOPPING=1")


def companion_executable() -> str:
    """The `companion` next to this interpreter (the venv's), else on PATH."""
    here = Path(sys.executable).with_name("companion")
    if here.exists():
        return str(here)
    found = shutil.which("companion")
    if found is None:
        raise UsageError("cannot find the `companion` command: install the package (pip install -e .) first")
    return found


def unit_text(connect: str, config: Path, user: str, working_dir: Path, executable: str,
              watchdog_s: float = WATCHDOG_S) -> str:
    """Each start logs into a new folder under the config's [log] dir (relative
    to WorkingDirectory), so a restart never writes over the flight before."""
    args = [executable, "run", "--connect", connect, "--config", str(config)]
    exec_start = " ".join(shlex.quote(a) for a in args)
    return f"""# written by `companion install-service`
[Unit]
Description=SoRTS MAVLink companion ({connect})
Wants=network-online.target
After=network-online.target
# a companion that keeps crashing stops being restarted: look at the journal
StartLimitIntervalSec=120
StartLimitBurst=5

[Service]
Type=notify
NotifyAccess=main
ExecStart={exec_start}
WorkingDirectory={working_dir}
User={user}
Environment=PYTHONUNBUFFERED=1
# a crash or a missed watchdog restarts it; a clean stop (SIGTERM) does not
Restart=on-failure
RestartSec=2
WatchdogSec={watchdog_s:g}
TimeoutStartSec=120
KillSignal=SIGTERM
TimeoutStopSec=20
StandardOutput=journal
StandardError=journal
SyslogIdentifier={UNIT_NAME}

[Install]
WantedBy=multi-user.target
"""


UNIT_NAME_RE = re.compile(r"[A-Za-z0-9_@-][A-Za-z0-9_.@-]*")   # systemd's unit name characters
USER_RE = re.compile(r"[A-Za-z_][A-Za-z0-9_.-]*\$?")              # POSIX user names


def _one_line(what: str, value: str) -> str:
    """A value that goes into the unit file: no line breaks or other control
    characters, which would add lines of their own to the unit."""
    if any(ord(c) < 32 or ord(c) == 127 for c in value):
        raise UsageError(f"{what} {value!r}: holds a control character (a line break would add a line to the unit)")
    return value


def install(connect: str, config: Path, unit_dir: Path, user: str | None = None, name: str = UNIT_NAME) -> Path:
    """Write the unit file; what to run next is printed by the command."""
    if not UNIT_NAME_RE.fullmatch(name):
        raise UsageError(f"--name {name!r}: a unit name is letters, digits and _ . @ - (no / or spaces)")
    if user is not None and not USER_RE.fullmatch(user):
        raise UsageError(f"--user {user!r}: not a user name")
    if user is not None:
        try:
            pwd.getpwnam(user)
        except KeyError:
            raise UsageError(f"--user {user!r}: no such user on this machine") from None
    _one_line("--connect", connect)
    _one_line("--config", str(config))
    config = config.resolve()
    if not config.is_file():
        raise UsageError(f"{config}: no such companion config file")
    if not unit_dir.is_dir():
        raise UsageError(f"{unit_dir}: no such folder for the unit file")
    _one_line("the working folder", str(Path.cwd().resolve()))
    text = unit_text(connect, config, user or getpass.getuser(), Path.cwd().resolve(), companion_executable())
    path = unit_dir / f"{name}.service"
    tmp = path.with_suffix(".service.tmp")
    tmp.write_text(text)
    tmp.replace(path)
    return path

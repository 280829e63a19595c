"""The ArduPlane SITL binary: found, checked, started and stopped.

Users bring their own build (ArduPilot's `build/sitl/bin/arduplane`); its
path comes from `--autopilot arduplane:PATH` or the ARDUPLANE_SITL variable.
The process runs in a scratch folder (it writes eeprom.bin, logs/ and
terrain/ where it runs), dies with its parent (PR_SET_PDEATHSIG), and is
stopped by its pid. Two failures of the firmware itself are caught here:
a defaults file that does not exist (it prints PANIC and spins at 100 % CPU:
the paths are checked before it starts, and a PANIC line stops it), and a
firmware that never answers (the caller's timeout, then `stop`).
"""
from __future__ import annotations

import ctypes
import logging
import os
import shutil
import signal
import socket
import subprocess
import threading
import weakref
from collections import deque
from dataclasses import dataclass
from pathlib import Path

from ..errors import SitlError

log = logging.getLogger(__name__)
ENV_VAR = "ARDUPLANE_SITL"
_PR_SET_PDEATHSIG = 1
# ports the firmware binds for instance I (ArduPilot's SITL: base + 10 I), checked free before it starts
_TCP_PORTS = (5760, 5762, 5763)
_UDP_PORTS = (5501, 9002, 9003, 9005)


class ArduPlaneError(SitlError, ValueError):
    """The ArduPlane SITL cannot be used: no binary, a bad file, no answer."""


def find_binary(path: str | Path | None = None) -> Path:
    """The firmware to run: `path`, else $ARDUPLANE_SITL; checked to be an
    executable file."""
    given = path or os.environ.get(ENV_VAR)
    if not given:
        raise ArduPlaneError(f"no ArduPlane SITL binary: give arduplane:PATH or set {ENV_VAR} "
                             "(ArduPilot's build/sitl/bin/arduplane, built with ./waf plane)")
    p = Path(given).expanduser()
    if not p.exists():
        raise ArduPlaneError(f"ArduPlane SITL binary {p}: no such file")
    if not p.is_file():
        raise ArduPlaneError(f"ArduPlane SITL binary {p}: not a file")
    if not os.access(p, os.X_OK):
        raise ArduPlaneError(f"ArduPlane SITL binary {p}: not executable (chmod +x {p})")
    return p.resolve()


def check_defaults(files) -> tuple[Path, ...]:
    """Every defaults file exists (a missing one makes the firmware panic and
    spin at 100 % CPU instead of saying so)."""
    out = []
    for f in files:
        p = Path(f)
        if not p.is_file():
            raise ArduPlaneError(f"ArduPlane defaults file {p}: no such file")
        if "," in str(p.resolve()):
            raise ArduPlaneError(f"ArduPlane defaults file {p}: its path holds a comma (the firmware "
                                 "splits --defaults on commas)")
        out.append(p.resolve())
    return tuple(out)


def _port_free(kind: int, port: int) -> bool:
    with socket.socket(socket.AF_INET, kind) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def free_instance(start: int = 1, stop: int = 250) -> int:
    """An instance number (-I) whose fixed ports are free now, so that
    several firmwares (and test workers) run side by side. The firmware keeps
    its instance in a byte: at most 255."""
    base = start + (os.getpid() * 7) % (stop - start)
    for k in range(stop - start):
        i = start + (base - start + k) % (stop - start)
        if all(_port_free(socket.SOCK_STREAM, p + 10 * i) for p in _TCP_PORTS) and \
                all(_port_free(socket.SOCK_DGRAM, p + 10 * i) for p in _UDP_PORTS):
            return i
    raise ArduPlaneError("no free ArduPlane SITL instance: every port range 5760+10*I is in use")


def _die_with_parent() -> None:
    """In the child before exec: SIGKILL when the parent dies, however it dies."""
    try:
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)
    except (OSError, AttributeError):
        pass


@dataclass(frozen=True)
class Launch:
    """How one firmware is started."""
    binary: Path
    defaults: tuple[Path, ...]
    home: tuple[float, float, float, float]      # lat deg, lon deg, alt m MSL, heading deg
    physics_port: int                            # our JSON socket (--sim-port-out)
    serials: dict                                # SERIALn -> device string ("udpclient:127.0.0.1:P")
    sysid: int = 1
    speedup: float = 1000.0                      # its own pacing: the world paces it
    instance: int = 1

    def argv(self) -> list[str]:
        lat, lon, alt, hdg = self.home
        argv = [str(self.binary), "--model", "JSON:127.0.0.1", "--speedup", f"{self.speedup:g}",
                "-I", str(self.instance), "--wipe", "--sim-port-out", str(self.physics_port),
                "--defaults", ",".join(str(p) for p in self.defaults),
                "--home", f"{lat:.7f},{lon:.7f},{alt:.2f},{hdg:.1f}", "--sysid", str(self.sysid)]
        for n, device in sorted(self.serials.items()):
            argv += [f"--serial{n}", device]
        return argv


class FirmwareProcess:
    """One running firmware. Its output is kept (the last lines for error
    messages, all of it in `folder`/arduplane.log)."""

    def __init__(self, launch: Launch, folder: Path):
        self.launch = launch
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.tail: deque[str] = deque(maxlen=40)
        self.panic: str | None = None
        self._log = open(self.folder / "arduplane.log", "w")
        log.info("starting %s in %s", " ".join(launch.argv()), self.folder)
        self.proc = subprocess.Popen(launch.argv(), cwd=self.folder, stdin=subprocess.DEVNULL,
                                     stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                     errors="replace", start_new_session=True, preexec_fn=_die_with_parent)
        self._finalizer = weakref.finalize(self, _kill, self.proc)
        self._reader = threading.Thread(target=self._read, name=f"arduplane-{self.proc.pid}", daemon=True)
        self._reader.start()

    @property
    def pid(self) -> int:
        return self.proc.pid

    def _read(self) -> None:
        for line in self.proc.stdout:
            line = line.rstrip("\n")
            self._log.write(line + "\n")
            self.tail.append(line)
            if self.panic is None and "PANIC" in line:
                self.panic = line.strip()
                _kill(self.proc)         # a panicking firmware spins at 100 % CPU: stop it now
        self._log.flush()

    def alive(self) -> bool:
        return self.proc.poll() is None

    def check(self) -> None:
        """An ArduPlaneError if the firmware panicked or exited."""
        if self.panic is not None:
            raise ArduPlaneError(f"ArduPlane SITL (pid {self.pid}) stopped: {self.panic}")
        rc = self.proc.poll()
        if rc is not None:
            raise ArduPlaneError(f"ArduPlane SITL (pid {self.pid}) exited with code {rc}: {self.last_words()}")

    def last_words(self, n: int = 3) -> str:
        lines = [ln.strip() for ln in list(self.tail) if ln.strip()]
        return " | ".join(lines[-n:]) or "no output"

    def stop(self, timeout: float = 1.0) -> None:
        """SIGTERM, then SIGKILL; the process is gone when this returns."""
        if self.proc.poll() is None:
            try:
                os.killpg(self.proc.pid, signal.SIGTERM)
            except ProcessLookupError:
                pass
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                _kill(self.proc)
        self._reader.join(2.0)
        self._log.close()
        self._finalizer.detach()


def _kill(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        try:
            proc.wait(5.0)
        except subprocess.TimeoutExpired:
            pass


def scratch_folder(parent: Path | None, name: str) -> Path:
    """Where a firmware runs: `parent/name` (kept with the run's outputs:
    its log and dataflash logs), or a temporary folder."""
    if parent is not None:
        folder = Path(parent) / name
        if folder.exists():
            shutil.rmtree(folder)
        folder.mkdir(parents=True)
        return folder
    import tempfile
    return Path(tempfile.mkdtemp(prefix=f"{name}-"))

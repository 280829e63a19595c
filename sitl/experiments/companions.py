"""Companion processes for the self-play experiment's MAVLink world: each
flies one agent through that agent's own vehicle endpoint over loopback
UDP, exactly as `companion run` flies an aircraft (the same process, the
same records), seeing the others only as ADS-B."""
from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

from companion.app.records import RecordsError, read_records
from companion.link.mavlink import free_udp_port  # noqa: F401  (the mavlink world's ports)


MAX_WALL_S = 3600              # a companion left behind (its parent killed) ends on its own


class CompanionProcess:

    def __init__(self, port: int, log_dir: Path, costmap: Path | None = None, params: Path | None = None,
                 config: Path | None = None, planner: str | None = None, max_wall_s: float = MAX_WALL_S,
                 response: str | None = None):
        self.port = port
        self.log_dir = Path(log_dir)
        self.cmd = [sys.executable, "-m", "companion.cli", "run", "--connect", f"udpin:127.0.0.1:{port}",
                    "--log-dir", str(self.log_dir), "--exit-when-landed", "--max-wall", str(int(max_wall_s))]
        for flag, value in (("--costmap", costmap), ("--params", params), ("--config", config),
                            ("--planner", planner), ("--response", response)):
            if value is not None:
                self.cmd += [flag, str(value)]
        self.proc: subprocess.Popen | None = None

    @property
    def started(self) -> bool:
        return self.proc is not None

    def start(self) -> "CompanionProcess":
        if self.log_dir.exists():          # an earlier run's episode: its records must not mix in
            shutil.rmtree(self.log_dir)
        self.log_dir.mkdir(parents=True)
        out = (self.log_dir / "companion.out").open("w")
        self.proc = subprocess.Popen(self.cmd, stdout=out, stderr=subprocess.STDOUT,
                                     env=dict(os.environ, PYTHONUNBUFFERED="1", OMP_NUM_THREADS="1"))
        out.close()
        return self

    @property
    def running(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def stop(self, timeout: float = 20.0) -> None:
        if self.running:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()

    def last_line(self) -> str:
        """The last thing it printed (why it ended, when it did)."""
        try:
            lines = (self.log_dir / "companion.out").read_text().strip().splitlines()
        except OSError:
            return ""
        return lines[-1] if lines else ""

    def records(self, kind: str) -> list[dict]:
        try:
            return [r for r in read_records(self.log_dir) if r.get("type") == kind]
        except RecordsError:                 # it never got as far as its header
            return []

    def summary(self) -> dict | None:
        try:
            return json.loads((self.log_dir / "summary.json").read_text())
        except (FileNotFoundError, json.JSONDecodeError):
            return None

"""The companion as a systemd service: the unit `companion install-service`
writes, and systemd's notify protocol spoken by `companion run`."""
from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import time

import pytest

from sitl_harness import ROOT, free_udp_port


def companion(*args, env=None, **kw):
    return subprocess.run([sys.executable, "-m", "companion.cli", *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=60, env=env, **kw)


def test_install_service_writes_a_unit_systemd_accepts(tmp_path):
    out = companion("install-service", "--connect", "/dev/ttyAMA0,921600", "--unit-dir", str(tmp_path),
                    "--name", "sorts-test")
    assert out.returncode == 0, out.stderr
    unit = (tmp_path / "sorts-test.service").read_text()
    for line in ("Type=notify", "Restart=on-failure", "WatchdogSec=10", "StandardOutput=journal",
                 "WantedBy=multi-user.target"):
        assert line in unit, line
    exec_start = next(x for x in unit.splitlines() if x.startswith("ExecStart="))
    exe, *argv = exec_start.split("=", 1)[1].split()
    assert os.path.isabs(exe) and os.path.basename(exe) == "companion" and os.access(exe, os.X_OK), exe
    assert argv[:3] == ["run", "--connect", "/dev/ttyAMA0,921600"]
    assert "--config /" in exec_start, "the config by its absolute path: the unit runs from anywhere"
    assert "systemctl enable --now sorts-test" in out.stdout
    if shutil.which("systemd-analyze") is None:
        pytest.skip("no systemd-analyze here to verify the unit with")
    verify = subprocess.run(["systemd-analyze", "verify", str(tmp_path / "sorts-test.service")],
                            capture_output=True, text=True, timeout=60)
    assert verify.returncode == 0, verify.stderr


@pytest.mark.parametrize("args, why", [
    (["--connect", "bogus:x"], "unknown MAVLink URL"),
    (["--connect", "udpin:0.0.0.0:14550", "--unit-dir", "/nonexistent/units"], "no such folder"),
    (["--connect", "udpin:0.0.0.0:14550", "--config", "/nonexistent/companion.toml"], "companion.toml"),
])
def test_install_service_refuses_bad_input_in_one_line(tmp_path, args, why):
    if "--unit-dir" not in args:
        args = args + ["--unit-dir", str(tmp_path)]
    out = companion("install-service", *args)
    assert out.returncode != 0 and why in out.stderr, out.stderr
    assert "Traceback" not in out.stderr and not list(tmp_path.glob("*.service"))


def test_run_tells_systemd_ready_watchdog_status_and_stopping(tmp_path, costmap):
    cm = tmp_path / "costmap.npz"
    costmap.save(cm)
    sock_path = tmp_path / "notify.sock"
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(str(sock_path))
    sock.settimeout(0.2)
    env = dict(os.environ, NOTIFY_SOCKET=str(sock_path), WATCHDOG_USEC="2000000", PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([sys.executable, "-m", "companion.cli", "run", "--connect",
                             f"udpin:127.0.0.1:{free_udp_port()}", "--log-dir", str(tmp_path / "log"),
                             "--costmap", str(cm)], cwd=ROOT, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    got: list[str] = []
    try:
        end = time.monotonic() + 60
        while time.monotonic() < end and sum(m == "WATCHDOG=1" for m in got) < 3:
            try:
                got.append(sock.recv(4096).decode())
            except TimeoutError:
                pass
        proc.send_signal(signal.SIGTERM)
        out, _ = proc.communicate(timeout=30)
        try:
            while True:
                got.append(sock.recv(4096).decode())
        except TimeoutError:
            pass
    finally:
        if proc.poll() is None:
            proc.kill()
        sock.close()
    assert proc.returncode == 0, out
    assert got and got[0].startswith("READY=1"), got[:3]
    assert sum(m == "WATCHDOG=1" for m in got) >= 3, got
    assert any(m.startswith("STATUS=CONNECTING") for m in got), got
    assert got[-1] == "STOPPING=1", got[-3:]

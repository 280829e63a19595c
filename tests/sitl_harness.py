"""Helpers for tests that fly the SITL as a separate process over loopback
MAVLink: free ports, scenario files, and a small pymavlink client that
waits on *sim* time (time_boot_ms), ArduPilot-autotest style."""
from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from pathlib import Path

from companion.link.mavlink import ML, PLANE_MODES, connect, free_udp_port  # noqa: F401  (the tests take it from here)

ROOT = Path(__file__).resolve().parent.parent


def start_mavproxy(args: list[str], cwd: Path, **kw) -> subprocess.Popen:
    """MAVProxy (the test extra) with `args`, in a session of its own: it
    forks, and a child left behind outlives the test (stop_mavproxy)."""
    import shutil
    exe = shutil.which("mavproxy.py", path=os.path.dirname(sys.executable)) or shutil.which("mavproxy.py")
    if exe is None:
        import pytest
        pytest.fail("mavproxy.py is not installed: pip install -e '.[test]'")
    return subprocess.Popen([sys.executable, exe, *args], cwd=cwd, start_new_session=True,
                            env=dict(os.environ, PYTHONUNBUFFERED="1"), **kw)


def stop_mavproxy(proc: subprocess.Popen) -> None:
    """MAVProxy and every process it forked: TERM to its session, then KILL."""
    import signal
    for sig in (signal.SIGTERM, signal.SIGKILL):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            return
        end = time.monotonic() + 10.0
        while time.monotonic() < end:
            proc.poll()                             # (reaped, the leader no longer counts)
            try:
                os.killpg(proc.pid, 0)              # anyone of the session left?
            except ProcessLookupError:
                return
            time.sleep(0.1)


def free_tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def scenario_file(path: Path, url: str, mode: str = "GUIDED", traffic: int = 0, duration: float = 900,
                  extra: str = "", spawn: str | None = None, wind: str = "from_deg = 250\nspeed_kt = 6") -> Path:
    spawn = spawn or "bearing_deg = 70\ndistance_nm = 5\naltitude_ft = 3000\nairspeed_kt = 90"
    text = f'''name = "test"
duration_s = {duration}
seed = 3
{extra}
[wind]
{wind}
[[aircraft]]
id = "OWN"
controller = "mavlink"
url = "{url}"
mode = "{mode}"
[aircraft.spawn]
{spawn}
'''
    for k in range(traffic):
        text += f'''
[[aircraft]]
id = "TFC{k + 1}"
controller = "pattern"
[aircraft.spawn]
bearing_deg = {200 + 60 * k}
distance_nm = 4
altitude_ft = {2800 + 200 * k}
airspeed_kt = 90
'''
    path.write_text(text)
    return path


def start_sitl(scenario: Path, out: Path, *flags: str) -> subprocess.Popen:
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.Popen([sys.executable, "-m", "sitl.cli", "run", "--scenario", str(scenario),
                             "--out", str(out), *flags], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def stop_sitl(proc: subprocess.Popen, timeout: float = 20.0) -> str:
    if proc.poll() is None:
        proc.terminate()
    try:
        out, _ = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, _ = proc.communicate()
    return out


class Client:
    """A companion-like pymavlink client: sysid 1, compid 191, heartbeats."""

    def __init__(self, url: str, sysid: int = 1, compid: int = 191):
        self.conn = connect(url, sysid, compid)
        self.latest: dict[str, object] = {}
        self.counts: dict[str, int] = {}
        self.acks: list = []
        self.all: list = []
        self.keep = False
        self.boot_ms = 0
        self._hb_wall = 0.0

    def heartbeat(self) -> None:
        self.conn.mav.heartbeat_send(ML.MAV_TYPE_ONBOARD_CONTROLLER, ML.MAV_AUTOPILOT_INVALID, 0, 0,
                                     ML.MAV_STATE_ACTIVE)

    def pump(self, seconds: float = 0.0, heartbeat: bool = True) -> None:
        end = time.monotonic() + seconds
        while True:
            if heartbeat and time.monotonic() - self._hb_wall > 0.5:
                self.heartbeat()
                self._hb_wall = time.monotonic()
            msg = self.conn.recv_match(blocking=True, timeout=0.01)
            while msg is not None:
                self._note(msg)
                msg = self.conn.recv_match(blocking=False)
            if time.monotonic() >= end:
                return

    def acked(self, command: int, seconds: float) -> bool:
        """Pump until a COMMAND_ACK of `command` is in or `seconds` have passed; whether one came."""
        end = time.monotonic() + seconds
        while not any(a.command == command for a in self.acks):
            if time.monotonic() >= end:
                return False
            self.pump(0.02)
        return True

    def _note(self, msg) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            return
        self.latest[kind] = msg
        self.counts[kind] = self.counts.get(kind, 0) + 1
        if self.keep:
            self.all.append(msg)
        if kind == "COMMAND_ACK":
            self.acks.append(msg)
        if hasattr(msg, "time_boot_ms") and msg.get_srcComponent() == 1:
            self.boot_ms = max(self.boot_ms, msg.time_boot_ms)

    @property
    def sim_s(self) -> float:
        return self.boot_ms / 1000.0

    def wait(self, what: str, cond=lambda m: True, timeout: float = 30.0):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            m = self.latest.get(what)
            if m is not None and cond(m):
                return m
            self.pump(0.02)
        raise AssertionError(f"timed out after {timeout:.0f} s waiting for {what}")

    def wait_sim(self, seconds: float, timeout: float = 120.0) -> None:
        """Wait `seconds` of the vehicle's clock."""
        self.pump(0.05)
        target = self.sim_s + seconds
        end = time.monotonic() + timeout
        while self.sim_s < target:
            if time.monotonic() > end:
                raise AssertionError(f"sim clock stuck at {self.sim_s:.1f} s (wanted {target:.1f})")
            self.pump(0.02)

    def _ack(self, command: int, timeout: float = 10.0) -> int:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            for i, a in enumerate(self.acks):
                if a.command == command:
                    del self.acks[i]
                    return a.result
            self.pump(0.01)
        raise AssertionError(f"no COMMAND_ACK for command {command}")

    def command_int(self, command: int, frame: int = 0, p1=0.0, p2=0.0, p3=0.0, p4=0.0,
                    x: int = 0, y: int = 0, z: float = 0.0) -> int:
        self.acks.clear()
        self.conn.mav.command_int_send(1, 1, frame, command, 0, 0, p1, p2, p3, p4, x, y, z)
        return self._ack(command)

    def command_long(self, command: int, *params: float) -> int:
        self.acks.clear()
        p = list(params) + [0.0] * (7 - len(params))
        self.conn.mav.command_long_send(1, 1, command, 0, *p)
        return self._ack(command)

    def set_mode(self, mode: str | int) -> int:
        """DO_SET_MODE by name ("GUIDED"); a number only to send one that does not exist."""
        number = PLANE_MODES[mode] if isinstance(mode, str) else mode
        return self.command_long(ML.MAV_CMD_DO_SET_MODE, ML.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, number)

    def set_param(self, name: str, value: float) -> float:
        """PARAM_SET; the value the vehicle answers with."""
        self.conn.mav.param_set_send(1, 1, name.encode(), float(value), ML.MAV_PARAM_TYPE_REAL32)
        return self.wait("PARAM_VALUE", lambda m: m.param_id == name).param_value

    def position(self):
        m = self.wait("GLOBAL_POSITION_INT")
        return m

    def heading_deg(self) -> float:
        return self.wait("VFR_HUD").heading

    def close(self) -> None:
        self.conn.close()


def angle_diff_deg(a: float, b: float) -> float:
    return abs((a - b + 180.0) % 360.0 - 180.0)



def fuzz_frames(rng, good: list[bytes], n: int) -> list[bytes]:
    """n hostile datagrams, in turn: random bytes, a good frame with one bit
    flipped, a good frame cut short, a valid MAVLink 2 header with garbage."""
    frames = []
    for i in range(n):
        kind = i % 4
        if kind == 0:
            frames.append(rng.randbytes(rng.randint(1, 280)))
        elif kind == 1:
            f = bytearray(rng.choice(good))
            f[rng.randrange(len(f))] ^= 1 << rng.randrange(8)
            frames.append(bytes(f))
        elif kind == 2:
            f = rng.choice(good)
            frames.append(f[:rng.randrange(1, len(f))])
        else:
            frames.append(bytes([0xFD, rng.randint(0, 255), 0, 0, 0, 1, 1]) + rng.randbytes(rng.randint(0, 60)))
    return frames

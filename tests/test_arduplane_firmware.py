"""The ArduPlane SITL firmware as the SITL's autopilot: what goes wrong
before a flight is one line naming it, and no firmware process is left
running (a panicking one spins at 100 % CPU until killed)."""
from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

from arduplane_harness import BINARY, firmware_processes, needs_firmware
from companion.airspace.airport import load_airport
from companion.types import AircraftState
from sitl.arduplane.firmware import ArduPlaneError, FirmwareProcess, Launch, find_binary, free_instance
from sitl.arduplane.gate import message_ids
from sitl.arduplane.physics import LATLON_TO_M, ServoMap, decode_servos, ned_from_home, state_message
from sitl.vehicle.aircraft_params import AircraftParams
from sitl_harness import ROOT

PARAMS_DIR = ROOT / "params"


def sitl_run(tmp_path, *args, env=None, scenario: Path | None = None) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "sitl.cli", "run", "--fast", "--duration", "30", "--out", str(tmp_path / "out")]
    if scenario is not None:
        cmd += ["--scenario", str(scenario)]
    return subprocess.run(cmd + list(args), cwd=ROOT, capture_output=True, text=True, timeout=180,
                          env=dict(os.environ, **(env or {})))


def one_line_error(r: subprocess.CompletedProcess) -> str:
    assert r.returncode == 2, r.stdout + r.stderr
    assert "Traceback" not in r.stderr, r.stderr
    errors = [ln for ln in r.stderr.splitlines() if ln.startswith("sitl: error:")]
    assert len(errors) == 1, r.stderr
    return errors[0]


# -- the binary ------------------------------------------------------------------------------

def test_no_binary_anywhere_says_where_to_give_it(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "ARDUPLANE_SITL"}
    r = subprocess.run([sys.executable, "-m", "sitl.cli", "run", "--fast", "--autopilot", "arduplane",
                        "--out", str(tmp_path / "out")], cwd=ROOT, capture_output=True, text=True, timeout=120, env=env)
    line = one_line_error(r)
    assert "ARDUPLANE_SITL" in line and "arduplane:PATH" in line


def test_a_missing_binary_is_named(tmp_path):
    line = one_line_error(sitl_run(tmp_path, "--autopilot", f"arduplane:{tmp_path / 'nowhere' / 'arduplane'}"))
    assert "no such file" in line and "nowhere" in line


def test_a_binary_that_is_not_executable_is_named(tmp_path):
    fake = tmp_path / "arduplane"
    fake.write_text("not a program\n")
    fake.chmod(0o644)
    line = one_line_error(sitl_run(tmp_path, "--autopilot", f"arduplane:{fake}"))
    assert "not executable" in line and f"chmod +x {fake}" in line


def test_an_unknown_autopilot_is_refused(tmp_path):
    line = one_line_error(sitl_run(tmp_path, "--autopilot", "px4"))
    assert "sitl, arduplane" in line and "'px4'" in line


def test_find_binary_prefers_the_path_given_then_the_environment(tmp_path, monkeypatch):
    exe = tmp_path / "ap"
    exe.write_text("#!/bin/sh\n")
    exe.chmod(0o755)
    monkeypatch.setenv("ARDUPLANE_SITL", str(exe))
    assert find_binary(None) == exe.resolve()
    with pytest.raises(ArduPlaneError, match="no such file"):
        find_binary(tmp_path / "other")


def test_an_aircraft_file_naming_a_defaults_file_that_does_not_exist_is_refused(tmp_path):
    """A defaults file that does not exist makes the firmware panic and spin:
    the aircraft file is refused before anything starts."""
    aircraft = tmp_path / "plane.toml"
    aircraft.write_text((PARAMS_DIR / "aircraft" / "c172p.toml").read_text().replace(
        'defaults = ["ardupilot/c172p.parm"]', 'defaults = ["ardupilot/no-such.parm"]'))
    scen = tmp_path / "s.toml"
    scen.write_text((PARAMS_DIR / "scenarios" / "kbtp_arrival.toml").read_text().replace(
        'aircraft_params = "aircraft/c172p.toml"', f'aircraft_params = "{aircraft}"'))
    line = one_line_error(sitl_run(tmp_path, "--autopilot", "arduplane:/bin/true", scenario=scen))
    assert "arduplane.defaults" in line and "no-such.parm" in line and "no such file" in line


# -- the pieces, without a firmware -----------------------------------------------------------

def test_a_servo_frame_decodes_and_anything_else_is_not_one():
    import struct
    frame = struct.pack("<HHI16H", 18458, 60, 7, *([1500, 1600, 1000, 1400] + [0] * 12))
    f = decode_servos(frame)
    assert f.rate_hz == 60 and f.count == 7 and f.pwm[:4] == (1500, 1600, 1000, 1400)
    assert decode_servos(b"\x00" * 40) is None and decode_servos(b"short") is None


def test_the_servo_map_reads_the_parameter_files_functions(tmp_path):
    parm = tmp_path / "p.parm"
    parm.write_text("SERVO1_FUNCTION 19\nSERVO2_FUNCTION 4\nSERVO6_FUNCTION 3\n")
    m = ServoMap.from_defaults([parm])
    c = m.controls((1500, 2000, 1750, 1500, 0, 1500) + (0,) * 10)
    assert c.elevator == 0.0 and c.aileron == 1.0 and c.throttle == 0.75 and c.flaps == 0.5
    assert c.rudder == 0.0, "a channel the firmware does not drive (0) is neutral"


def test_positions_are_converted_as_ardupilots_location_does():
    home = (40.0, -80.0, 300.0)
    n, e, d = ned_from_home(40.001, -79.999, 350.0, home)
    assert n == pytest.approx(1e4 * LATLON_TO_M)                   # 1e-3 deg = 1e4 units of 1e-7 deg
    assert e == pytest.approx(1e4 * LATLON_TO_M * math.cos(math.radians(40.0005)))
    assert d == pytest.approx(-50.0)


def test_the_state_message_is_what_sim_json_parses():
    """SIM_JSON.cpp reads vectors with sscanf("[%f, %f, %f]") right after the
    key's colon: no space there, a comma and a space between numbers."""
    msg = state_message(1.5, (0.1, -0.2, 0.3), (0.0, 0.0, -9.81), (10.0, 20.0, -30.0), (0.01, 0.02, 3.0),
                        (40.0, -5.0, 1.0), 45.0).decode()
    assert msg.startswith("\n{") and msg.endswith("}\n")
    assert '"gyro":[0.1, -0.2, 0.3]' in msg and '"position":[10.0000, 20.0000, -30.0000]' in msg
    assert '"timestamp":1.500000' in msg and '"airspeed":45' in msg
    import json
    assert json.loads(msg)["velocity"] == [40.0, -5.0, 1.0]


def test_the_gate_finds_message_ids_in_v1_and_v2_frames():
    from companion.link.mavlink import ML

    class Wire:
        data = b""

        def write(self, b):
            Wire.data += bytes(b)
    mav = ML.MAVLink(Wire(), srcSystem=1, srcComponent=191)
    mav.heartbeat_send(ML.MAV_TYPE_ONBOARD_CONTROLLER, ML.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    mav.system_time_send(0, 1000)
    assert list(message_ids(Wire.data)) == [(0, 1, 191), (2, 1, 191)]
    assert list(message_ids(b"\x00\x01garbage")) == []


# -- with the firmware -------------------------------------------------------------------------

@needs_firmware
def test_a_panicking_firmware_is_stopped_and_named(tmp_path):
    """The firmware's own failure (its defaults file gone): PANIC is caught
    from its output, the process killed, the error says what it printed."""
    import time
    launch = Launch(Path(BINARY).resolve(), (tmp_path / "gone.parm",), (40.0, -80.0, 300.0, 0.0), 9,
                    {0: "none", 1: "none", 2: "none"}, instance=free_instance())
    proc = FirmwareProcess(launch, tmp_path / "fw")
    try:
        deadline = time.monotonic() + 30
        while proc.panic is None and time.monotonic() < deadline:
            time.sleep(0.05)
        with pytest.raises(ArduPlaneError, match="PANIC"):
            proc.check()
        time.sleep(0.2)
        assert not proc.alive(), "a panicking firmware spins at 100 % CPU: it was killed"
    finally:
        proc.stop()
    assert not firmware_processes(str(tmp_path))


@needs_firmware
def test_a_firmware_that_never_heartbeats_is_a_one_line_error_and_stopped(tmp_path):
    """SERIAL1 (the SITL's link to it) not MAVLink: no heartbeat in the
    aircraft file's heartbeat_within_s of firmware time."""
    bad = tmp_path / "no-serial1.parm"
    bad.write_text("SERIAL1_PROTOCOL -1\n")
    aircraft = tmp_path / "plane.toml"
    aircraft.write_text((PARAMS_DIR / "aircraft" / "c172p.toml").read_text().replace(
        'defaults = ["ardupilot/c172p.parm"]',
        f'defaults = ["{PARAMS_DIR / "ardupilot" / "c172p.parm"}", "{bad}"]'))
    scen = tmp_path / "s.toml"
    scen.write_text((PARAMS_DIR / "scenarios" / "kbtp_arrival.toml").read_text().replace(
        'aircraft_params = "aircraft/c172p.toml"', f'aircraft_params = "{aircraft}"'))
    line = one_line_error(sitl_run(tmp_path, "--autopilot", f"arduplane:{BINARY}", scenario=scen))
    assert "no heartbeat on SERIAL1" in line and "SERIAL1_PROTOCOL" in line
    assert not firmware_processes(str(tmp_path))


@needs_firmware
def test_the_firmware_boots_on_the_c172p_and_hands_over_in_its_mode(tmp_path):
    """Booted on the synthetic flight, armed, homed on the field, in GUIDED
    at the spawn: the world's t = 0 at the scenario's spawn point, level."""
    from sitl.arduplane.vehicle import ArduPlaneVehicle
    airport, params = load_airport(), AircraftParams.load()
    v = ArduPlaneVehicle("T", params, airport, 1, settings=params.arduplane, binary=find_binary(BINARY),
                         companion_url=None, lockstep=False, out_dir=tmp_path)
    try:
        v.start_air(AircraftState(0.0, 6000.0, 2000.0, airport.field_elevation + 600.0, math.radians(250.0), 46.0),
                    (0.0, 0.0), "GUIDED")
        h = v.harness
        assert h.mode == "GUIDED" and h.armed
        assert h.home_alt is None or abs(h.home_alt - airport.field_elevation) < 0.5
        assert h.params.get("ADSB_ICAO_ID") == v.icao
        assert math.dist(v.state.position[:2], (6000.0, 2000.0)) < 150.0, "handed over about where it spawns"
        for _ in range(200):                     # ten seconds flown by the firmware
            v.step(0.05)
        assert v.crash is None and abs(v.state.alt - (airport.field_elevation + 600.0)) < 20.0
        assert any("CWD: companion watchdog on" in text for _, text in h.events)
    finally:
        v.close()
    assert not firmware_processes(str(tmp_path))


# -- what the firmware is measured and tuned with --------------------------------------------

@needs_firmware
def test_primitive_fidelity_flies_the_primitives_through_the_firmware(tmp_path):
    """Two primitives flown by ArduPlane, the targets sent as the companion
    sends them: the level one ends near its prediction, the 60-kt
    1000-ft/min climb is beyond the c172p (it makes ~620); one firmware flew
    them all, none left."""
    import json
    from companion import units
    from companion.sorts import load_planner_params
    p = load_planner_params().primitives
    level = p.nearest(units.kt_to_mps(80), 0.0, 0.0)
    steep = p.nearest(units.kt_to_mps(60), 0.0, units.fpm_to_mps(1000))
    res = subprocess.run([sys.executable, "-m", "sitl.cli", "primitive-fidelity", "--autopilot", f"arduplane:{BINARY}",
                          "--actions", f"{level},{steep}", "--jobs", "1", "--out", str(tmp_path)],
                         capture_output=True, text=True, cwd=ROOT, timeout=900)
    assert res.returncode == 0, res.stderr[-2000:]
    runs = [json.loads(line) for line in (tmp_path / "runs.jsonl").read_text().splitlines()]
    assert len(runs) == 12 and {r["autopilot"] for r in runs} == {"arduplane"} and not any(r["crashed"] for r in runs)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert [u["action"] for u in summary["cannot_fly"]] == [steep]
    steady_level = [r for r in runs if r["action"] == level and r["wind_kt"] == 0
                    and r["start_airspeed_kt"] == r["primitive"]["airspeed_kt"]]
    assert steady_level and all(r["end_error_m"] < 40.0 for r in steady_level)
    assert not firmware_processes(str(tmp_path))


@needs_firmware
def test_autotune_flies_the_firmwares_autotune_and_prints_its_gains(tmp_path):
    res = subprocess.run([sys.executable, "-m", "sitl.cli", "autotune", "--autopilot", f"arduplane:{BINARY}",
                          "--roll-s", "40", "--pitch-s", "20", "--out", str(tmp_path)],
                         capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert res.returncode == 0, res.stderr[-2000:]
    said = [line for line in (res.stdout + res.stderr).splitlines() if line.startswith("  t=")]
    assert any("autotune" in line.lower() for line in said), said      # the firmware's own words on the tune
    gains = dict(line.split() for line in res.stdout.splitlines() if line[:1].isupper() and "_" in line.split()[0])
    assert {"RLL_RATE_P", "RLL_RATE_I", "PTCH_RATE_P", "PTCH_RATE_FF"} <= gains.keys(), res.stdout
    assert all(float(v) >= 0 for v in gains.values())
    assert not firmware_processes(str(tmp_path))

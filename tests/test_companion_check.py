"""`companion check`: the pre-flight check against the SITL, and against a
SITL whose ADS-B receiver is off (set as a ground station would)."""
from __future__ import annotations

import subprocess
import sys

from sitl_harness import ROOT, Client, free_udp_port, scenario_file, start_sitl, stop_sitl


def run_check(port: int, listen: float = 12.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "companion.cli", "check", "--connect",
                           f"udpin:127.0.0.1:{port}", "--listen", str(listen)],
                          cwd=ROOT, capture_output=True, text=True, timeout=120)


def lines_of(out: str) -> dict[str, str]:
    """item name -> its status (PASS / WARN / FAIL)."""
    rows = {}
    for line in out.splitlines():
        parts = line.split(None, 2)
        if len(parts) >= 2 and parts[0] in ("PASS", "WARN", "FAIL"):
            rows[line[6:].split("  ")[0].strip()] = parts[0]
    return rows


def test_check_passes_against_the_sitl_and_names_adsb_off(tmp_path):
    port = free_udp_port()
    scen = scenario_file(tmp_path / "s.toml", f"udpout:127.0.0.1:{port}", traffic=2, duration=300)
    proc = start_sitl(scen, tmp_path / "out", "--realtime")
    try:
        ok = run_check(port)
        assert ok.returncode == 0, ok.stdout + ok.stderr
        rows = lines_of(ok.stdout)
        for item in ("link", "system id", "vehicle", "position", "vehicle clock", "wind", "ADS-B",
                     "stream requests", "GUIDED targets", "MIS_RESTART", "airspeed sensor", "FLTMODE_GCSBLOCK",
                     "TECS_LAND_ARSPD", "companion watchdog", "own address"):
            assert rows.get(item) == "PASS", (item, ok.stdout)
        assert rows["AVD_ENABLE"] == "WARN", "the SITL's ADS-B avoidance is off: no backstop, said so"
        assert "check: passed" in ok.stdout

        gcs = Client(f"udpin:127.0.0.1:{port}", sysid=255, compid=190)      # a ground station
        try:
            gcs.pump(1.0)
            for name, value in (("ADSB_TYPE", 0), ("MIS_RESTART", 1), ("ARSPD_USE", 0),
                                ("FLTMODE_GCSBLOCK", 1 << 13), ("CWD_ENABLE", 0)):
                assert gcs.set_param(name, value) == value
        finally:
            gcs.close()
        off = run_check(port)
    finally:
        stop_sitl(proc)
    assert off.returncode == 1, off.stdout + off.stderr
    rows = lines_of(off.stdout)
    assert rows["ADS-B"] == "FAIL" and "ADSB_TYPE = 0" in off.stdout, off.stdout
    assert rows["link"] == "PASS" and rows["position"] == "PASS"
    # each says what to set
    assert rows["airspeed sensor"] == "FAIL" and "ARSPD_USE = 1" in off.stdout
    assert rows["FLTMODE_GCSBLOCK"] == "FAIL" and "blocks GUIDED" in off.stdout and "clear bit 13" in off.stdout
    assert rows["MIS_RESTART"] == "WARN" and "set MIS_RESTART = 0" in off.stdout
    assert rows["companion watchdog"] == "WARN" and "CWD_ENABLE = 0" in off.stdout
    assert "check: FAILED (3 failed" in off.stdout


def test_check_with_nothing_on_the_link_fails_clearly():
    out = run_check(free_udp_port(), listen=2.0)
    assert out.returncode == 1
    assert "FAIL  link" in out.stdout and "no autopilot heartbeat in 2 s" in out.stdout
    assert "Traceback" not in out.stderr

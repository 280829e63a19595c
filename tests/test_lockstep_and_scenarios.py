"""Lockstep makes a flight with a companion repeatable; scenario errors name the key."""
import csv
import subprocess
import sys
import time

import numpy as np
import pytest

from companion.config import ConfigError
from companion.link.mavlink import PLANE_MODES
from companion.link.mavlink import ML
from sitl.scenario import DEFAULT_SCENARIO, load_scenario
from sitl_harness import ROOT, Client, free_udp_port, scenario_file, start_sitl, stop_sitl


def lockstep_flight(tmp_path, name: str, seconds: int = 80, stall_at: int = 5) -> tuple[list, list]:
    """A companion that answers each SYSTEM_TIME second with a heartbeat, turns
    at second 10, and thinks for a full wall second at `stall_at`."""
    port = free_udp_port()
    scen = scenario_file(tmp_path / f"{name}.toml", f"udpout:127.0.0.1:{port}", traffic=1,
                         duration=seconds, wind='from_deg = 250\nspeed_kt = 10\nturbulence = "light"')
    proc = start_sitl(scen, tmp_path / name, "--fast", "--lockstep")
    c = Client(f"udpin:127.0.0.1:{port}")
    seen, stall, hello = -1, None, 0.0
    try:
        deadline = time.monotonic() + 120
        while proc.poll() is None and time.monotonic() < deadline:
            c.pump(0.002, heartbeat=False)
            st = c.latest.get("SYSTEM_TIME")
            if st is None or st.time_boot_ms // 1000 <= seen:
                if seen == -1 and time.monotonic() - hello > 0.2:
                    c.heartbeat()            # hello, until the first second arrives
                    hello = time.monotonic()
                continue
            seen = st.time_boot_ms // 1000
            if seen == 2:
                c.conn.mav.command_long_send(1, 1, ML.MAV_CMD_DO_SET_MODE, 0,
                                             ML.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                             PLANE_MODES["GUIDED"], 0, 0, 0, 0, 0)
            if seen == 10:
                c.conn.mav.command_int_send(1, 1, 0, ML.MAV_CMD_GUIDED_CHANGE_HEADING, 0, 0, 1, 120.0, 3.0, 0, 0, 0, 0)
            if seen == stall_at:
                t0 = c.sim_s
                time.sleep(1.0)              # thinking: the sim must wait
                c.pump(0.01, heartbeat=False)
                stall = c.sim_s - t0
            c.heartbeat()
    finally:
        c.close()
        out = stop_sitl(proc)
    assert proc.returncode == 0, out[-2000:]
    with (tmp_path / name / "trajectory.csv").open() as fh:
        rows = [r for r in csv.DictReader(fh)]
    return rows, [stall]


@pytest.mark.slow
def test_lockstep_waits_for_the_companion_and_repeats_exactly(tmp_path):
    a, stall_a = lockstep_flight(tmp_path, "a")
    b, _ = lockstep_flight(tmp_path, "b")
    assert stall_a[0] is not None and stall_a[0] <= 1.0        # the sim did not run on
    own_a = [r for r in a if r["id"] == "OWN"]
    own_b = [r for r in b if r["id"] == "OWN"]
    assert len(own_a) >= 80
    assert own_a == own_b                                       # bit-identical trajectories
    hdg = float(own_a[-1]["heading_deg"])
    assert abs(hdg - 120.0) < 5                                 # the turn at second 10 was flown


def test_a_companion_silent_too_long_is_let_go_then_waited_for_again_once_heard(tmp_path):
    """Silent for 3 s (a link outage) with a 1-s lockstep timeout: the
    aircraft flies on without it; heard again, the sim waits for it again."""
    import json
    port = free_udp_port()
    scen = scenario_file(tmp_path / "s.toml", f"udpout:127.0.0.1:{port}", traffic=0, duration=120)
    proc = start_sitl(scen, tmp_path / "out", "--speedup", "20", "--lockstep", "--lockstep-timeout", "1")
    c = Client(f"udpin:127.0.0.1:{port}")
    seen, hello, silent_run, stall = -1, 0.0, None, None
    try:
        deadline = time.monotonic() + 120
        while proc.poll() is None and time.monotonic() < deadline and stall is None:
            c.pump(0.002, heartbeat=False)
            st = c.latest.get("SYSTEM_TIME")
            if st is None or st.time_boot_ms // 1000 <= seen:
                if seen == -1 and time.monotonic() - hello > 0.2:
                    c.heartbeat()
                    hello = time.monotonic()
                continue
            seen = st.time_boot_ms // 1000
            if seen == 5:                       # the outage
                t0 = c.sim_s
                end = time.monotonic() + 3.0
                while time.monotonic() < end:
                    c.pump(0.01, heartbeat=False)
                silent_run = c.sim_s - t0
            elif silent_run is not None and seen > 5 + silent_run + 3:
                t0 = c.sim_s
                time.sleep(0.5)                 # thinking, back in lockstep: the sim must wait
                c.pump(0.01, heartbeat=False)
                stall = c.sim_s - t0
            c.heartbeat()
    finally:
        c.close()
        stop_sitl(proc)
    assert silent_run is not None and silent_run > 10, f"the aircraft flew on through the outage ({silent_run})"
    assert stall is not None and stall <= 1.0, f"waited for again after it was heard ({stall})"
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    ml = summary["aircraft"][0]["mavlink"]
    assert ml["lockstep_released"] == 1 and ml["lockstep_rejoined"] == 1
    assert summary["ended_by"] == "stopped"


def test_scenario_errors_name_the_key(tmp_path):
    base = DEFAULT_SCENARIO.read_text()
    cases = {
        "speed_kt = 8": ("speed_kt = -3", "wind.speed_kt"),
        'controller = "pattern"': ('controller = "autopilot"', "controller"),
        'icao = "A1B2C3"': ('icao = "XYZ"', "icao"),
        "distance_nm = 5\n": ("distance_nm = 5\ncolour = 3\n", "colour"),
        "altitude_ft = 3000": ("altitude_ft = 1300", "altitude_ft"),
    }
    for old, (new, key) in cases.items():
        path = tmp_path / "bad.toml"
        path.write_text(base.replace(old, new, 1))
        with pytest.raises(ConfigError, match=key):
            load_scenario(path)
    path.write_text(base + "\n[[aircraft]]\nid = \"T1\"\ncontroller = \"pattern\"\n"
                    "[aircraft.spawn]\nbearing_deg = 1\ndistance_nm = 3\naltitude_ft = 3000\n")
    with pytest.raises(ConfigError, match="unique"):
        load_scenario(path)
    path.write_text(base.replace('name = "kbtp-arrival"', 'name = "x'))
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_scenario(path)
    for crowd, key in (("aircraft = -1", "crowd.aircraft"), ("inner_nm = 5\nouter_nm = 4", "crowd.outer_nm"),
                       ("altitude_ft = [8000, 4000]", "crowd.altitude_ft"), ("planes = 3", "crowd.planes")):
        path.write_text(base.replace("[mavlink]", f"[crowd]\n{crowd}\n[mavlink]"))
        with pytest.raises(ConfigError, match=key):
            load_scenario(path)


def test_a_crowd_holds_its_orbits_and_is_heard_like_any_aircraft():
    """Each crowd aircraft flies its circle (within a tenth of its radius
    after ten minutes) at its altitude in the configured band; the watch
    finds the ownship's closest approach to any of them."""
    from sitl.traffic.crowd import CrowdConfig, CrowdWatch, spawn_crowd
    from sitl.world import World
    from companion.rules.separation import SeparationVolume
    world = World((3.0, -2.0), 0.5)
    cfg = CrowdConfig(aircraft=20)
    ids = spawn_crowd(world, cfg, "26", seed=3)
    assert ids[0] == "C001" and len(ids) == 20
    watch = CrowdWatch((SeparationVolume("los", 200.0), SeparationVolume("nmac", 152.4, 30.48)))
    assert [v.name for v in watch.volumes] == ["nmac"], "a horizontal-only volume would count overflights"
    for _ in range(1200):
        world.step()
    for ident in ids:
        ac = world.aircraft[ident]
        c = ac.controller
        r = np.hypot(ac.state.east - c.centre[0], ac.state.north - c.centre[1])
        assert abs(r - cfg.orbit_radius_m) < 0.1 * cfg.orbit_radius_m, (ident, r)
        assert 4000 * 0.3048 - 1 <= ac.state.alt <= 8000 * 0.3048 + 1
    first = world.aircraft[ids[0]].state.position
    watch.update({"OWN": first + np.array([0.0, 100.0, 20.0])}, np.array([world.aircraft[i].state.position
                                                                       for i in ids]))
    s = watch.summary("OWN")
    assert s["closest_slant_m"] == pytest.approx(np.hypot(100.0, 20.0), abs=0.1) and s["nmac_s"] == 1


def test_sitl_run_reports_a_bad_scenario_without_a_traceback(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text(DEFAULT_SCENARIO.read_text().replace("speed_kt = 8", "speed_kt = 'fast'"))
    res = subprocess.run([sys.executable, "-m", "sitl.cli", "run", "--scenario", str(path), "--fast"],
                         cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert res.returncode == 2
    assert "wind.speed_kt" in res.stderr and "Traceback" not in res.stderr
    res = subprocess.run([sys.executable, "-m", "sitl.cli", "run", "--scenario", str(tmp_path / "none.toml")],
                         cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert res.returncode == 2 and "file not found" in res.stderr


def test_default_scenario_loads():
    sc = load_scenario()
    assert sc.runway.ident == "26"
    assert [a.controller for a in sc.aircraft] == ["mavlink", "pattern", "pattern"]
    assert sc.aircraft[0].icao == 0xA1B2C3


def test_bad_mavlink_urls_are_refused_clearly():
    from companion.link.mavlink import LinkError, connect
    for url, why in [("udpout:no-such-host.invalid:14550", "cannot resolve host"),
                     ("udpout:127.0.0.1", "HOST:PORT"), ("carrier-pigeon:1:2", "unknown MAVLink URL"),
                     ("udpin:127.0.0.1:99999", "HOST:PORT"), ("", "URL is needed")]:
        with pytest.raises(LinkError, match=why):
            connect(url, 1, 1)


@pytest.mark.parametrize("name", ["kpao", "kded", "k38d", "k00v"])      # (K12N is too short: test_any_airport)
def test_a_scenario_flown_at_another_airport_keeps_its_geometry_above_that_field(name):
    from companion.config import params_path
    home = load_scenario()
    there = load_scenario(DEFAULT_SCENARIO, params_path("airports", f"{name}.toml"))
    assert there.airport.icao == name.upper() and there.name == f"{home.name}@{name.upper()}"
    for a, b in zip(home.aircraft, there.aircraft, strict=True):
        assert (b.spawn.bearing, b.spawn.distance) == (a.spawn.bearing, a.spawn.distance)
        assert b.spawn.altitude - there.airport.field_elevation == pytest.approx(
            a.spawn.altitude - home.airport.field_elevation)
    # the runway in use: the new field's own, the one the scenario's wind favours there of those long enough
    usable = there.airport.usable_runways(there.runway_needed)
    assert there.runway in usable and there.runway_needed > 0
    assert there.runway.headwind(there.wind_en) == max(r.headwind(there.wind_en) for r in usable)


def test_a_scenario_whose_traffic_names_a_runway_the_other_airport_lacks_is_refused(tmp_path):
    from companion.config import params_path
    path = tmp_path / "s.toml"
    path.write_text(DEFAULT_SCENARIO.read_text().replace(
        '''id = "T1"\ncontroller = "pattern"''', '''id = "T1"\ncontroller = "pattern"\nrunway = "26"''')
        .replace('airport = "airports/kbtp.toml"', f'airport = "{params_path("airports", "kbtp.toml")}"'))
    load_scenario(path)
    with pytest.raises(ConfigError, match=r"aircraft\[1\].runway.*KPAO has no runway '26'"):
        load_scenario(path, params_path("airports", "kpao.toml"))

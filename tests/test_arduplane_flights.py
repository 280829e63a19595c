"""CI flights with the real ArduPlane SITL firmware as the ownship's
autopilot (ARDUPLANE_SITL; skipped without it): the firmware flies the
JSBSim c172p through ArduPilot's JSON backend, in lockstep with the world
and, through the sim clock, with the companion, which talks to the
firmware's own MAVLink port; the traffic reaches it as ADSB_VEHICLE that the
firmware forwards. Each flight asserts what the issue asks of it on the
SITL's truth and the companion's records."""
from __future__ import annotations

import os
import subprocess
import sys
import time

import pytest

from arduplane_harness import BINARY, firmware_processes, needs_firmware
from companion.airspace.airport import load_airport
from companion_harness import Aircraft, Flight, Scenario
from sitl.mavlink.relay import UdpRelay
from sitl_harness import ROOT, free_udp_port, start_mavproxy, stop_mavproxy

pytestmark = [pytest.mark.slow, needs_firmware]
AIRPORT = load_airport()


@pytest.fixture(scope="module")
def costmap_file(tmp_path_factory, costmap):
    path = tmp_path_factory.mktemp("costmap") / "costmap.npz"
    costmap.save(path)
    return path


def flight(tmp_path, costmap_file, scenario, **kw) -> Flight:
    kw.setdefault("max_wall_s", 600.0)
    return Flight(tmp_path, scenario, costmap_file, autopilot=f"arduplane:{BINARY}", **kw)


def flown(tmp_path, costmap_file, scenario, **kw):
    f = flight(tmp_path, costmap_file, scenario, **kw)
    f.start()
    r = f.finish()
    assert not firmware_processes(str(tmp_path)), "the firmware was stopped with the SITL"
    return r


def test_a_the_default_scenario_lands_on_the_centreline(tmp_path, costmap_file):
    """The demo's scenario flown by ArduPlane: on the runway, within 10 m of
    the centreline, in its first third, no loss of separation."""
    r = flown(tmp_path, costmap_file, Scenario(traffic=[
        Aircraft("T1", "pattern", 230, 5, 2800, 95), Aircraft("T2", "pattern", 350, 4.5, 3200, 95)]))
    r.assert_landed_safely()
    r.assert_touchdown_on_the_runway(AIRPORT, within_m=10.0)
    r.assert_commands_acked()
    r.assert_flew_to_landing()
    fw = r.own["firmware"]
    assert fw["adsb_injected"] > 100, "the traffic reached the firmware as ADS-B"
    assert r.companion["traffic"].get("new", 0) >= 2, "and the firmware forwarded both aircraft"
    # the companion kept the sim clock all the way (the gate lets it go once it has ended, landed)
    assert fw["lockstep"]["rejoined"] == 0 and fw["lockstep"]["released"] <= 1
    said = [text for _, text in fw["statustext"]]
    assert any(t.startswith("Flare") for t in said), "ArduPlane's own landing flared"


def test_b_traffic_converging_on_the_downwind(tmp_path, costmap_file):
    r = flown(tmp_path, costmap_file, Scenario(own_spawn=(100, 4.0, 2800), traffic=[
        Aircraft("T1", "pattern", 150, 3.5, 2600, 90), Aircraft("T2", "pattern", 10, 3.5, 3000, 90)]))
    r.assert_landed_safely()
    r.assert_touchdown_on_the_runway(AIRPORT, within_m=10.0)
    r.assert_flew_to_landing()


def test_c_an_aircraft_on_final_makes_the_companion_go_around(tmp_path, costmap_file):
    """A pilot landing straight in on runway 08, head-on down the final the
    ownship is flying to 26 in AUTO: the companion takes it out of the
    landing (ArduPlane's own avoidance does nothing on final), climbs out and
    lands after."""
    r = flown(tmp_path, costmap_file, Scenario(own_spawn=(70, 2.8, 2065), own_airspeed_kt=70, own_heading_deg=252,
                                               traffic=[Aircraft("T1", "pattern", 252, 3.0, 2100, 80, heading_deg=72,
                                                                 runway="08", entry="straight_in")]))
    assert r.companion["go_arounds"] >= 1, r.story()
    events = [e["what"] for e in r.of_type("event")]
    assert any("go around" in w for w in events), events
    r.assert_landed_safely()
    r.assert_touchdown_on_the_runway(AIRPORT, within_m=10.0)


def test_d_a_10_s_link_cut_the_firmwares_watchdog_holds_loiter_the_companion_resumes(tmp_path, costmap_file):
    """The link cut both ways for 10 s of wall time mid-flight: the gate lets
    the silent companion go after 2 s and the firmware flies on (at up to
    8x; not faster: the firmware's flights are sensitive to load, and with
    this one at 16x two suite runs in a row each failed another of them);
    the Lua watchdog (params/ardupilot/companion_watchdog.lua) takes GUIDED
    to LOITER after 5 s without the companion's heartbeat; back, the
    companion asks for GUIDED again and lands."""
    f = flight(tmp_path, costmap_file, Scenario(own_spawn=(70, 3.0, 2500), traffic=[
        Aircraft("T1", "pattern", 230, 4, 2800, 95)]),
        pace=("--speedup", "8", "--lockstep", "--lockstep-timeout", "2"))
    relay = UdpRelay(free_udp_port(), f.companion_port).start()
    f.via(relay.listen_port)
    try:
        f.start()
        f.wait_for("three decisions", lambda r: r["type"] == "decision" and r["t"] >= 100, timeout=300)
        relay.cut(10.0)
        f.wait_for("failsafe", lambda r: r["type"] == "failsafe" and r["active"], timeout=60)
        f.wait_for("back to FLYING", lambda r: r["type"] == "state" and r["from"] == "FAILSAFE"
                   and r["to"] == "FLYING", timeout=120)
        r = f.finish()
    finally:
        relay.stop()
    assert not firmware_processes(str(tmp_path))
    said = [text for _, text in r.own["firmware"]["statustext"]]
    assert any(t.startswith("CWD: companion lost") and "mode 12" in t for t in said), said
    back = [x for x in r.of_type("state") if x["from"] == "FAILSAFE"][0]
    assert "LOITER" in back["why"], back
    assert r.own["firmware"]["lockstep"]["released"] >= 1 and r.own["firmware"]["lockstep"]["rejoined"] >= 1
    r.assert_landed_safely()
    r.assert_flew_to_landing(between=("FAILSAFE",))


def test_e_companion_check_against_the_firmware(tmp_path):
    """`companion check` on the firmware's own port once it is flying (at 2x,
    no lockstep): 4.7's parameter names, every item PASS but ArduPlane's own
    ADS-B avoidance, which a crew decides on."""
    port = free_udp_port()
    # the traffic within ArduPilot's ADS-B list radius of the ownship (ADSB_LIST_RADIUS)
    scen = Scenario(traffic=[Aircraft("T1", "pattern", 60, 3.5, 2800, 95)]).write(
        tmp_path / "scenario.toml", f"udpout:127.0.0.1:{port}")
    sitl = subprocess.Popen([sys.executable, "-m", "sitl.cli", "run", "--scenario", str(scen), "--speedup", "2",
                             "--duration", "120", "--autopilot", f"arduplane:{BINARY}", "--out", str(tmp_path / "sitl")],
                            cwd=ROOT, env=dict(os.environ, PYTHONUNBUFFERED="1"),
                            stdout=(tmp_path / "sitl.out").open("w"), stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + 120
        while "a ground station on" not in (tmp_path / "sitl.out").read_text() and time.monotonic() < deadline:
            assert sitl.poll() is None, (tmp_path / "sitl.out").read_text()
            time.sleep(0.2)
        out = subprocess.run([sys.executable, "-m", "companion.cli", "check", "--connect", f"udpin:127.0.0.1:{port}",
                              "--listen", "30"], cwd=ROOT, capture_output=True, text=True, timeout=120)
    finally:
        sitl.terminate()
        sitl.wait(30)
    assert not firmware_processes(str(tmp_path))
    rows = {}
    for line in out.stdout.splitlines():
        parts = line.split(None, 1)
        if parts and parts[0] in ("PASS", "WARN", "FAIL"):
            rows[line[6:].split("  ")[0].strip()] = parts[0]
    assert out.returncode == 0, out.stdout + out.stderr
    assert "(MAV_SYSID)" in out.stdout and "MAV1_ADSB" in out.stdout, "ArduPlane 4.7's names"
    for item in ("link", "system id", "GUIDED targets", "vehicle", "position", "vehicle clock", "ADS-B",
                 "MIS_RESTART", "airspeed sensor", "FLTMODE_GCSBLOCK", "TECS_LAND_ARSPD", "companion watchdog",
                 "own address", "stream requests"):
        assert rows.get(item) == "PASS", (item, out.stdout)
    assert rows["AVD_ENABLE"] == "WARN", out.stdout


def test_f_mavproxy_as_ground_station_on_a_second_port_while_the_companion_flies(tmp_path, costmap_file,
                                                                                 monkeypatch):
    """MAVProxy on the firmware's SERIAL2 (TCP) while the companion flies on
    SERIAL0: it sees the vehicle and the companion's STATUSTEXTs (ArduPilot
    routes them), and the flight lands as without it."""
    home = tmp_path / "home"
    home.mkdir()
    monkeypatch.setenv("HOME", str(home))
    monkeypatch.setenv("MPLCONFIGDIR", str(home / ".mpl"))
    f = flight(tmp_path, costmap_file, Scenario(traffic=[Aircraft("T1", "pattern", 230, 5, 2800, 95)]))
    f.start()
    gcs_port = None
    for _ in range(600):                              # the SITL prints the ground station's port at start
        text = (tmp_path / "sitl.out").read_text() if (tmp_path / "sitl.out").exists() else ""
        if "a ground station on tcp:127.0.0.1:" in text:
            gcs_port = int(text.split("a ground station on tcp:127.0.0.1:")[1].split()[0])
            break
        time.sleep(0.1)
    assert gcs_port, "the SITL named the firmware's ground station port"
    out = tmp_path / "mavproxy.out"
    listen = free_udp_port()                        # what MAVProxy passes on, as to a map or a second screen
    from companion.link.mavlink import connect, read_messages
    tap = connect(f"udpin:127.0.0.1:{listen}", 255, 191)
    mp = start_mavproxy([f"--master=tcp:127.0.0.1:{gcs_port}", "--no-state", f"--out=udp:127.0.0.1:{listen}"],
                        tmp_path, stdin=subprocess.PIPE, stdout=out.open("w"), stderr=subprocess.STDOUT, text=True)
    texts, vehicle_heartbeats = [], 0
    try:
        ended, deadline = None, time.monotonic() + 900.0
        # and what is still on its way: the firmware, held by the gate until the ended companion is let
        # go, routes its last words then
        while ended is None or (time.monotonic() < ended + 20.0 and not any("LANDED" in t for t in texts)):
            assert time.monotonic() < deadline, "the companion never ended:\n" + (tmp_path / "sitl.out").read_text()[-2000:]
            for m in read_messages(tap):
                if m.get_type() == "STATUSTEXT" and m.get_srcComponent() == 191:
                    texts.append(m.text)
                elif m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1:
                    vehicle_heartbeats += 1
            if ended is None and f.companion.poll() is not None:
                ended = time.monotonic()
            time.sleep(0.05)
        r = f.finish()
    finally:
        stop_mavproxy(mp)
        tap.close()
    assert not firmware_processes(str(tmp_path))
    r.assert_landed_safely()
    r.assert_touchdown_on_the_runway(AIRPORT, within_m=10.0)
    seen = out.read_text()
    assert "online system 1" in seen and "Detected vehicle 1:191" in seen, seen[-2000:]
    assert vehicle_heartbeats > 100, "the ground station heard the vehicle all along"
    # what the companion says to the ground station reaches it through the firmware's routing
    assert any("SoRTS LANDING: short final" in t for t in texts) and any("SoRTS LANDED" in t for t in texts), texts


def test_g_a_self_play_episode_with_the_companions_aircraft_flown_by_arduplane(tmp_path, costmap_file):
    """`sitl selfplay --world mavlink --autopilot arduplane`: A1 flown by the
    firmware and its companion among in-process SoRTS traffic, seed 21
    episode 1: both land with no loss of separation, A1 on the centreline,
    the companion LANDED, the firmware stopped with the episode."""
    import json

    from companion.aircraft import ApproachProfile, Performance
    from companion.airspace.airport import PatternRules
    from companion.sorts import load_planner_params
    from companion.sorts import CostMap
    from companion.sorts import DEFAULT_SORTS_PARAMS
    from sitl.arduplane.firmware import find_binary
    from sitl.experiments.config import SelfPlayConfig
    from sitl.experiments.selfplay import Setup, run_episode
    from sitl.vehicle.aircraft_params import AircraftParams
    params = load_planner_params()
    setup = Setup(airport=AIRPORT, rules=PatternRules.load(),
                  params=params.for_aircraft(Performance.load(), ApproachProfile.load()),
                  config=SelfPlayConfig.load(), costmap=CostMap.load(costmap_file, AIRPORT, params.costmap),
                  planner="sorts", world="mavlink", aircraft=AircraftParams.load(), companions=1, work_dir=tmp_path,
                  costmap_file=costmap_file, params_file=DEFAULT_SORTS_PARAMS, autopilot="arduplane",
                  autopilot_path=find_binary(BINARY))
    ep = run_episode(setup, 2, 21, 1)
    agents = {a["id"]: a for a in ep["agents"]}
    assert all(a["outcome"] == "success" and not a["los"] and not a["nmac"] for a in agents.values()), \
        {k: a["outcome"] for k, a in agents.items()}
    td = agents["A1"]["touchdown"]
    assert td["runway"] == ep["runway"] and abs(td["off_centreline_m"]) < 10 and td["past_threshold_m"] > 0
    folder = tmp_path / "companions" / "s21_e001_A1"
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["state"] == "LANDED" and summary["failsafes"] == 0, summary["states"][-2:]
    header = json.loads((folder / "decisions.jsonl").read_text().splitlines()[0])
    assert header["response"] == "arduplane", "it planned with the firmware's response"
    assert not firmware_processes(str(tmp_path))

"""Interoperability with clients we did not write: MAVSDK 4.x (native
binding) and MAVProxy, headless, against `sitl run` over loopback."""
import asyncio
import json
import subprocess
import time

import pytest

from companion.link.mavlink import PLANE_MODES
from companion.link.mavlink import ML
from sitl_harness import Client, free_udp_port, scenario_file, start_mavproxy, start_sitl, stop_mavproxy, stop_sitl


@pytest.fixture
def private_home(tmp_path, monkeypatch):
    """MAVSDK and MAVProxy write caches into $HOME."""
    home = tmp_path / "home"
    home.mkdir()
    monkeypatch.setenv("HOME", str(home))
    monkeypatch.setenv("XDG_CACHE_HOME", str(home / ".cache"))
    monkeypatch.setenv("MPLCONFIGDIR", str(home / ".mpl"))
    return home


async def _mavsdk_session(url: str, seconds: float) -> dict:
    from mavsdk.asyncio import Configuration, Mavsdk
    from mavsdk.asyncio.plugins.info import InfoAsync
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
    from mavsdk.asyncio.plugins.transponder import TransponderAsync
    cfg = Configuration.create_manual(1, 191, True)          # a companion: sysid 1, compid 191
    out = {"positions": [], "traffic": [], "version": None}
    async with Mavsdk(cfg) as sdk:
        await sdk.add_any_connection(url)
        system = await sdk.first_autopilot(timeout_s=30.0)
        assert system is not None, "MAVSDK found no autopilot"
        tel, tr = TelemetryAsync(system), TransponderAsync(system)

        async def positions():
            async for p in tel.subscribe_position():
                out["positions"].append((p.latitude_deg, p.longitude_deg, p.absolute_altitude_m))

        async def traffic():
            async for a in tr.subscribe_transponder():
                out["traffic"].append((a.icao_address, a.callsign, a.absolute_altitude_m))

        tasks = [asyncio.ensure_future(positions()), asyncio.ensure_future(traffic())]
        await asyncio.sleep(seconds)
        try:
            v = await asyncio.wait_for(InfoAsync(system).get_version(), 10)
            out["version"] = (v.flight_sw_major, v.flight_sw_minor, v.flight_sw_patch)
        except Exception as exc:          # reported, and asserted on below
            out["version"] = f"error: {exc}"
        for t in tasks:
            t.cancel()
    return out


@pytest.mark.slow
def test_mavsdk_connects_streams_position_and_sees_traffic(tmp_path, private_home):
    port = free_udp_port()
    scen = scenario_file(tmp_path / "s.toml", f"udpout:127.0.0.1:{port}", traffic=2)
    proc = start_sitl(scen, tmp_path / "out", "--speedup", "2")
    try:
        got = asyncio.run(_mavsdk_session(f"udpin://127.0.0.1:{port}", 6.0))
    finally:
        stop_sitl(proc)
    assert len(got["positions"]) > 20, len(got["positions"])       # ~10 Hz of sim time
    lat, lon, alt = got["positions"][-1]
    assert 40.7 < lat < 40.9 and -80.1 < lon < -79.8 and 800 < alt < 1000
    callsigns = {c for _, c, _ in got["traffic"]}
    assert callsigns == {"TFC1", "TFC2"}, callsigns
    assert got["version"] == (4, 6, 2), got["version"]


@pytest.mark.slow
def test_mavproxy_headless_sees_mode_and_position_and_relays_a_command(tmp_path, private_home):
    vehicle_port, out_port = free_udp_port(), free_udp_port()
    scen = scenario_file(tmp_path / "s.toml", f"udpout:127.0.0.1:{vehicle_port}", mode="LOITER")
    proc = start_sitl(scen, tmp_path / "out", "--speedup", "2")
    logs = tmp_path / "mavproxy.log"
    mp = start_mavproxy([f"--master=udpin:127.0.0.1:{vehicle_port}", "--daemon", "--no-state",
                         f"--out=udp:127.0.0.1:{out_port}", "--cmd=set heartbeat 1"],
                        tmp_path, stdin=subprocess.DEVNULL, stdout=logs.open("w"), stderr=subprocess.STDOUT)
    client = Client(f"udpin:127.0.0.1:{out_port}")
    try:
        # a second client behind MAVProxy sees the vehicle's heartbeat and position ...
        hb = client.wait("HEARTBEAT", lambda m: m.get_srcSystem() == 1 and m.get_srcComponent() == 1,
                         timeout=60)
        assert hb.custom_mode == PLANE_MODES["LOITER"]
        pos = client.wait("GLOBAL_POSITION_INT", timeout=30)
        assert 40.7 < pos.lat / 1e7 < 40.9
        # ... and its commands are relayed to the vehicle and the ACKs back
        assert client.set_mode("GUIDED") == ML.MAV_RESULT_ACCEPTED
        assert client.command_int(ML.MAV_CMD_GUIDED_CHANGE_SPEED, 0, 0, 40.0, 0) == ML.MAV_RESULT_ACCEPTED
        client.wait("HEARTBEAT", lambda m: m.get_srcComponent() == 1
                    and m.custom_mode == PLANE_MODES["GUIDED"], timeout=30)
        time.sleep(3.0)                                  # let MAVProxy print what it saw
    finally:
        client.close()
        stop_mavproxy(mp)
        stop_sitl(proc)
    text = logs.read_text()
    assert "GUIDED" in text, text[-3000:]            # MAVProxy announced the mode change
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    results = summary["aircraft"][0]["mavlink"]["results"]
    assert results.get("ACCEPTED", 0) >= 2

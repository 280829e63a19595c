"""A named flight against `sitl run` over loopback MAVLink: ArduPlane's GUIDED
slew commands, checked on sim time, and refused outside GUIDED."""
import math

import pytest

from companion.link.mavlink import PLANE_MODES
from companion.link.mavlink import ML
from sitl_harness import Client, angle_diff_deg, free_udp_port, scenario_file, start_sitl, stop_sitl

ACCEPTED, DENIED, FAILED = ML.MAV_RESULT_ACCEPTED, ML.MAV_RESULT_DENIED, ML.MAV_RESULT_FAILED
REL = ML.MAV_FRAME_GLOBAL_RELATIVE_ALT


@pytest.fixture(params=["4.6"])
def sitl(tmp_path, request):
    port = free_udp_port()
    scen = scenario_file(tmp_path / "s.toml", f"udpout:127.0.0.1:{port}", mode="LOITER",
                         extra=f'[mavlink]\nfirmware = "{request.param}"')
    proc = start_sitl(scen, tmp_path / "out", "--speedup", "15")
    client = Client(f"udpin:127.0.0.1:{port}")
    try:
        client.wait("HEARTBEAT", timeout=60)
        yield client, proc, tmp_path / "out"
    finally:
        client.close()
        stop_sitl(proc)


def mode_of(client) -> int:
    return client.wait("HEARTBEAT", lambda m: m.get_srcComponent() == 1).custom_mode


@pytest.mark.slow
@pytest.mark.parametrize("sitl", ["4.5"], indirect=True)
def test_guided_heading_climb_and_speed_settle_on_sim_time(sitl):
    c, proc, out = sitl
    assert mode_of(c) == PLANE_MODES["LOITER"]
    # outside GUIDED, ArduPlane refuses the slew commands with FAILED
    assert c.command_int(ML.MAV_CMD_GUIDED_CHANGE_SPEED, 0, 0, 40.0, 0) == FAILED
    assert c.command_int(ML.MAV_CMD_GUIDED_CHANGE_ALTITUDE, REL, 0, 0, 2.5, z=1000.0) == FAILED
    assert c.command_int(ML.MAV_CMD_GUIDED_CHANGE_HEADING, 0, 1, 90.0, 3.0) == FAILED
    assert c.set_mode("GUIDED") == ACCEPTED
    c.wait("HEARTBEAT", lambda m: m.custom_mode == PLANE_MODES["GUIDED"])

    c.pump(0.5)
    h0 = c.heading_deg()
    rel0 = c.position().relative_alt / 1000.0
    target_hdg = (h0 - 90.0) % 360.0
    target_rel = rel0 + 500 * 0.3048
    target_speed = 40.0                                          # m/s, from ~46
    assert c.command_int(ML.MAV_CMD_GUIDED_CHANGE_HEADING, 0, 1, target_hdg, 3.0) == ACCEPTED   # heading, 3 m/s/s
    assert c.command_int(ML.MAV_CMD_GUIDED_CHANGE_ALTITUDE, REL, 0, 0, 2.5, z=target_rel) == ACCEPTED
    assert c.command_int(ML.MAV_CMD_GUIDED_CHANGE_SPEED, 0, 0, target_speed, 0) == ACCEPTED
    t0 = c.sim_s
    c.wait_sim(30)
    climb = c.wait("VFR_HUD").climb
    assert 1.8 < climb < 3.2, f"climbing at {climb:.2f} m/s, commanded 2.5"
    c.wait_sim(120 - (c.sim_s - t0))
    hud = c.wait("VFR_HUD")
    rel = c.position().relative_alt / 1000.0
    assert angle_diff_deg(hud.heading, target_hdg) <= 3, (hud.heading, target_hdg)
    assert abs(rel - target_rel) < 10, (rel, target_rel)
    assert abs(hud.airspeed - target_speed) < 1.5, hud.airspeed

    # a mode change clears the targets, and the commands are refused again (ArduPlane 4.5, which
    # honours the climb rate: the endpoint copies it when the scenario says so)
    assert c.set_mode("LOITER") == ACCEPTED
    assert c.command_int(ML.MAV_CMD_GUIDED_CHANGE_HEADING, 0, 1, 10.0, 3.0) == FAILED
    assert c.set_mode("GUIDED") == ACCEPTED
    assert c.set_mode("GUIDED") == ACCEPTED            # same mode: no reset


@pytest.mark.slow
def test_bad_parameters_are_denied(sitl):
    c, proc, out = sitl
    assert c.command_long(ML.MAV_CMD_DO_CHANGE_SPEED, 0, 38.0, -1) == FAILED    # LOITER
    assert c.command_long(ML.MAV_CMD_COMPONENT_ARM_DISARM, 1) == ACCEPTED
    assert c.set_mode("GUIDED") == ACCEPTED
    assert c.command_long(ML.MAV_CMD_DO_CHANGE_SPEED, 0, 38.0, -1) == ACCEPTED
    assert c.command_long(ML.MAV_CMD_DO_CHANGE_SPEED, 1, 20.0, -1) == ACCEPTED  # groundspeed: ignored
    assert c.command_long(ML.MAV_CMD_DO_CHANGE_SPEED, 0, 99.0, -1) == DENIED
    nan = math.nan
    assert c.command_int(ML.MAV_CMD_GUIDED_CHANGE_SPEED, 0, 0, nan, 0) == DENIED
    assert c.command_int(ML.MAV_CMD_GUIDED_CHANGE_SPEED, 0, 1, 30.0, 0) == DENIED            # groundspeed type
    assert c.command_int(ML.MAV_CMD_GUIDED_CHANGE_SPEED, 0, 0, 99.0, 0) == DENIED            # above AIRSPEED_MAX
    assert c.command_int(ML.MAV_CMD_GUIDED_CHANGE_SPEED, 0, 0, 30.0, -1) == DENIED
    assert c.command_int(ML.MAV_CMD_GUIDED_CHANGE_ALTITUDE, REL, 0, 0, 2.5, z=nan) == DENIED
    assert c.command_int(ML.MAV_CMD_GUIDED_CHANGE_ALTITUDE, ML.MAV_FRAME_LOCAL_NED, 0, 0, 2.5, z=300.0) == DENIED
    assert c.command_int(ML.MAV_CMD_GUIDED_CHANGE_ALTITUDE, REL, 0, 0, 2.5, z=0.0) == DENIED
    assert c.command_int(ML.MAV_CMD_GUIDED_CHANGE_ALTITUDE, REL, 0, 0, 2.5, z=50000.0) == DENIED
    assert c.command_int(ML.MAV_CMD_GUIDED_CHANGE_HEADING, 0, 1, 360.0, 3.0) == DENIED
    assert c.command_int(ML.MAV_CMD_GUIDED_CHANGE_HEADING, 0, 7, 90.0, 3.0) == DENIED
    assert c.command_int(ML.MAV_CMD_GUIDED_CHANGE_HEADING, 0, 1, nan, 3.0) == DENIED
    assert c.command_int(ML.MAV_CMD_GUIDED_CHANGE_HEADING, 0, 1, 90.0, -2.0) == DENIED
    assert c.command_long(ML.MAV_CMD_DO_SET_MODE, ML.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, nan) == DENIED
    assert c.command_long(ML.MAV_CMD_DO_SET_MODE, 0, PLANE_MODES["GUIDED"]) == DENIED   # no custom-mode flag
    assert c.set_mode(99) == FAILED                                   # no such mode
    assert c.command_long(ML.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0) == FAILED   # disarm in flight
    assert c.command_long(ML.MAV_CMD_USER_1) == ML.MAV_RESULT_UNSUPPORTED
    # the COMMAND_LONG form (ArduPilot >= 4.5 reads it as COMMAND_INT, frame GLOBAL)
    assert c.command_long(ML.MAV_CMD_GUIDED_CHANGE_SPEED, 0, 38.0, 0) == ACCEPTED
    assert c.command_long(ML.MAV_CMD_GUIDED_CHANGE_ALTITUDE, 0, 0, 2.0, 0, 0, 0, nan) == DENIED
    # still flying, still answering
    assert c.command_int(ML.MAV_CMD_GUIDED_CHANGE_SPEED, 0, 0, 42.0, 0) == ACCEPTED


@pytest.mark.slow
def test_as_arduplane_4_6_a_climb_rate_hardly_moves_the_aircraft_and_rate_0_is_a_step(sitl):
    """ArduPlane 4.6-4.7 re-anchor 43001's demand at the aircraft's altitude on
    every loop (issue #33846): measured on the real firmware, a 2 m/s rate moved
    it 3-8 m in 60 s, the same command with rate 0 took it 91 m in 20 s."""
    c, proc, out = sitl
    assert c.set_mode("GUIDED") == ACCEPTED
    c.wait("HEARTBEAT", lambda m: m.custom_mode == PLANE_MODES["GUIDED"])
    c.pump(0.5)
    rel0 = c.position().relative_alt / 1000.0
    assert c.command_int(ML.MAV_CMD_GUIDED_CHANGE_ALTITUDE, REL, 0, 0, 2.0, z=rel0 + 150.0) == ACCEPTED
    c.wait_sim(60)
    moved = c.position().relative_alt / 1000.0 - rel0
    assert abs(moved) < 15, f"a 2 m/s rate moved it {moved:.0f} m in 60 s (ArduPlane 4.6+: a few metres)"
    rel1 = c.position().relative_alt / 1000.0
    assert c.command_int(ML.MAV_CMD_GUIDED_CHANGE_ALTITUDE, REL, 0, 0, 0.0, z=rel1 + 60.0) == ACCEPTED
    c.wait_sim(30)
    assert c.position().relative_alt / 1000.0 - rel1 > 40, "rate 0 is a step the autopilot climbs at its limit"

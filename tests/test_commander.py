"""Commands to the autopilot (companion.link.commander): the GUIDED targets as
COMMAND_INT, ACK matching, retries, the set-up queue, and the mission upload,
all through the real pymavlink encoder and decoded back."""
from __future__ import annotations

import math

import pytest

from companion.airspace.airport import load_airport
from companion.link.commander import Commander, MissionUpload
from companion.link.mavlink import ML, PLANE_MODES, connect, read_messages
from companion.link.vehicle import LinkConfig, MavlinkVehicle
from companion.types import GuidedTargets, MissionItem
from companion.units import G
from sitl_harness import free_udp_port

SPEED, ALTITUDE, HEADING = (ML.MAV_CMD_GUIDED_CHANGE_SPEED, ML.MAV_CMD_GUIDED_CHANGE_ALTITUDE,
                            ML.MAV_CMD_GUIDED_CHANGE_HEADING)
INTERVAL = ML.MAV_CMD_SET_MESSAGE_INTERVAL
ACCEPTED, DENIED, FAILED = ML.MAV_RESULT_ACCEPTED, ML.MAV_RESULT_DENIED, ML.MAV_RESULT_FAILED
HOME_ALT = 380.39
FLOAT32 = dict(rel=1e-6, abs=1e-4)


class Wire:
    """What `write` was given: the bytes on the link."""

    def __init__(self):
        self.data = bytearray()

    def write(self, b):
        self.data += b


class Link:
    """A pymavlink encoder writing to a Wire, a decoder reading it back, a clock the test moves."""

    def __init__(self):
        self.wire = Wire()
        self.mav = ML.MAVLink(self.wire, srcSystem=1, srcComponent=191)
        self.decoder = ML.MAVLink(None)
        self.now = 100.0

    def clock(self):
        return self.now

    def sent(self) -> list:
        """The messages written since the last call, decoded."""
        msgs = self.decoder.parse_buffer(bytes(self.wire.data)) or []
        self.wire.data.clear()
        return msgs


@pytest.fixture
def link():
    return Link()


@pytest.fixture
def cmd(link):
    return Commander(link.mav, 1, 1, link.clock, ack_timeout_s=1.0, retries=2)


def targets(airspeed=25.0, climb_rate=2.5, altitude=700.0, heading=math.radians(90.0), lateral_accel=3.0):
    return GuidedTargets(airspeed, climb_rate, altitude, heading, lateral_accel)


def sent_targets(cmd, link, **kw) -> dict:
    """Send GUIDED targets; the COMMAND_INTs that went out, by command number."""
    cmd.send_targets(targets(**kw), HOME_ALT)
    msgs = link.sent()
    assert [m.get_type() for m in msgs] == ["COMMAND_INT"] * 3
    return {m.command: m for m in msgs}


def items():
    return [MissionItem(0, ML.MAV_CMD_NAV_WAYPOINT, 40.7765890, -79.9510200, 380.0),
            MissionItem(1, ML.MAV_CMD_NAV_WAYPOINT, 40.8000001, -79.9000009, 700.0, (0.0, 0.0, 0.0, 1.5)),
            MissionItem(2, ML.MAV_CMD_NAV_LAND, 40.7799999, -79.9400001, 381.0)]


def upload(link, **kw) -> MissionUpload:
    return MissionUpload(link.mav, 1, 1, items(), link.clock, **kw)


# -- the GUIDED targets ---------------------------------------------------------------------

def test_send_targets_sends_speed_altitude_heading_in_order_to_the_target(cmd, link):
    cmd.send_targets(targets(), HOME_ALT)
    msgs = link.sent()
    assert [m.command for m in msgs] == [SPEED, ALTITUDE, HEADING]
    assert all((m.target_system, m.target_component) == (1, 1) for m in msgs)
    assert all(m.get_srcSystem() == 1 and m.get_srcComponent() == 191 for m in msgs)
    assert set(cmd.pending) == {SPEED, ALTITUDE, HEADING}


def test_the_speed_target_is_an_airspeed_in_frame_global(cmd, link):
    m = sent_targets(cmd, link, airspeed=27.3)[SPEED]
    assert m.frame == ML.MAV_FRAME_GLOBAL
    assert m.param1 == ML.SPEED_TYPE_AIRSPEED
    assert m.param2 == pytest.approx(27.3, **FLOAT32)
    assert m.param3 == 0.0


def altitude_sent(cmd, link, t, goal, rate, aircraft_alt):
    cmd.send_targets(targets(altitude=goal, climb_rate=rate), HOME_ALT, aircraft_alt, t)
    m = {m.command: m for m in link.sent()}[ALTITUDE]
    assert m.frame == ML.MAV_FRAME_GLOBAL_RELATIVE_ALT
    assert m.param3 == 0.0, "a non-zero rate is ignored by ArduPlane 4.6-4.7 (issue #33846)"
    return m.z + HOME_ALT


def test_without_the_aircraft_altitude_the_goal_goes_out_above_home_as_a_step(cmd, link):
    m = sent_targets(cmd, link, altitude=700.0, climb_rate=3.5)[ALTITUDE]
    assert m.frame == ML.MAV_FRAME_GLOBAL_RELATIVE_ALT
    assert m.param3 == 0.0
    assert m.z == pytest.approx(700.0 - HOME_ALT, **FLOAT32)


def test_a_climb_goes_out_as_an_altitude_that_moves_at_the_rate_with_rate_0(cmd, link):
    lead = cmd.altitude.lead_s
    sent = [altitude_sent(cmd, link, t, 700.0, 2.0, 500.0 + 1.5 * t) for t in range(0, 120, 10)]
    assert sent[0] == pytest.approx(500.0 + 2.0 * lead, abs=0.01)      # from the aircraft, `lead` ahead
    assert sent[3] == pytest.approx(500.0 + 2.0 * (30 + lead), abs=0.01)   # at the asked rate, not the aircraft's
    assert sent[-1] == pytest.approx(700.0, abs=0.01)                   # and never past the goal
    assert max(sent) == pytest.approx(700.0, abs=0.01)


def test_a_descent_moves_down_and_stops_at_the_goal(cmd, link):
    sent = [altitude_sent(cmd, link, t, 400.0, 5.0, 600.0) for t in (0.0, 10.0, 100.0)]
    assert sent[0] == pytest.approx(600.0 - 5.0 * cmd.altitude.lead_s, abs=0.01)
    assert sent[1] == pytest.approx(600.0 - 5.0 * (10 + cmd.altitude.lead_s), abs=0.01)
    assert sent[2] == pytest.approx(400.0, abs=0.01)


def test_a_new_goal_starts_from_where_the_aircraft_is(cmd, link):
    altitude_sent(cmd, link, 0.0, 700.0, 2.0, 500.0)
    altitude_sent(cmd, link, 20.0, 700.0, 2.0, 530.0)
    # the next primitive: a new goal, ramped from the aircraft's 535 m, not from the old ramp
    assert altitude_sent(cmd, link, 21.0, 600.0, 2.0, 535.0) == pytest.approx(535.0 + 2.0 * cmd.altitude.lead_s,
                                                                             abs=0.01)


def test_a_rate_of_0_is_the_goal_at_once(cmd, link):
    assert altitude_sent(cmd, link, 0.0, 700.0, 0.0, 500.0) == pytest.approx(700.0, abs=0.01)


def test_cancel_starts_the_next_climb_from_the_aircraft_again(cmd, link):
    altitude_sent(cmd, link, 0.0, 700.0, 2.0, 500.0)
    cmd.cancel()
    assert altitude_sent(cmd, link, 50.0, 700.0, 2.0, 520.0) == pytest.approx(520.0 + 2.0 * cmd.altitude.lead_s,
                                                                             abs=0.01)


@pytest.mark.parametrize("heading_rad, degrees", [
    (0.0, 0.0), (math.pi / 2, 90.0), (-math.pi / 2, 270.0), (2 * math.pi + math.radians(10.0), 10.0),
    (math.radians(359.9), 359.9),
])
def test_the_heading_target_is_compass_degrees_in_0_360(cmd, link, heading_rad, degrees):
    m = sent_targets(cmd, link, heading=heading_rad, lateral_accel=4.0)[HEADING]
    assert m.frame == ML.MAV_FRAME_GLOBAL
    assert m.param1 == ML.HEADING_TYPE_HEADING
    assert m.param2 == pytest.approx(degrees, **FLOAT32)
    assert 0.0 <= m.param2 < 360.0
    assert m.param3 == pytest.approx(4.0, **FLOAT32)


@pytest.mark.parametrize("deg", [359.9999, 359.99999999, 360.0 - 1e-12])
def test_a_heading_just_below_360_goes_out_as_0_not_360(cmd, link, deg):
    m = sent_targets(cmd, link, heading=math.radians(deg))[HEADING]
    assert m.param2 == 0.0


def test_no_lateral_accel_limit_goes_out_as_the_roll_limit(cmd, link):
    m = sent_targets(cmd, link, lateral_accel=0.0)[HEADING]
    assert m.param3 == pytest.approx(G * math.tan(math.radians(30.0)), **FLOAT32)
    cmd.limits.roll_limit = math.radians(45.0)
    m = sent_targets(cmd, link, lateral_accel=0.0)[HEADING]
    assert m.param3 == pytest.approx(G, **FLOAT32)


@pytest.mark.parametrize("asked, low", [(5.0, True), (45.0, False)])
def test_the_airspeed_is_kept_inside_the_autopilot_limits(cmd, link, asked, low):
    cmd.limits.airspeed_min, cmd.limits.airspeed_max = 12.0, 30.0
    sent = sent_targets(cmd, link, airspeed=asked)[SPEED].param2
    assert 12.0 < sent < 30.0
    assert sent == pytest.approx(12.0 if low else 30.0, abs=0.02)


def test_an_airspeed_inside_the_limits_is_sent_as_asked(cmd, link):
    cmd.limits.airspeed_min, cmd.limits.airspeed_max = 12.0, 30.0
    assert sent_targets(cmd, link, airspeed=22.0)[SPEED].param2 == pytest.approx(22.0, **FLOAT32)


def test_the_true_airspeed_goes_out_as_equivalent_airspeed_at_the_aircrafts_altitude(cmd, link):
    """ArduPlane holds EAS: 50 m/s true at 1500 m MSL is 46.5 m/s equivalent (ISA)."""
    cmd.send_targets(targets(airspeed=50.0), HOME_ALT, altitude=1500.0)
    speed = {m.command: m for m in link.sent()}[SPEED]
    assert speed.param2 == pytest.approx(50.0 * math.sqrt((1 - 2.25577e-5 * 1500.0) ** 4.25588), rel=1e-5)
    assert 46.0 < speed.param2 < 47.0


# -- ACKs --------------------------------------------------------------------------------

def test_on_ack_matches_by_command_and_counts_the_result_by_name(cmd, link):
    cmd.send_targets(targets(), HOME_ALT)
    cmd.on_ack(ALTITUDE, ACCEPTED)
    assert set(cmd.pending) == {SPEED, HEADING}
    assert cmd.stats.results[("GUIDED_CHANGE_ALTITUDE", "ACCEPTED")] == 1
    assert cmd.result_of(ALTITUDE) == ("GUIDED_CHANGE_ALTITUDE", "ACCEPTED", 100.0)
    assert cmd.result_of(SPEED) is None
    assert cmd.stats.as_dict()["results"] == {"GUIDED_CHANGE_ALTITUDE ACCEPTED": 1}


def test_an_in_progress_ack_keeps_the_command_pending(cmd, link):
    cmd.set_mode(PLANE_MODES["GUIDED"])
    cmd.on_ack(ML.MAV_CMD_DO_SET_MODE, ML.MAV_RESULT_IN_PROGRESS)
    assert ML.MAV_CMD_DO_SET_MODE in cmd.pending
    assert cmd.stats.results == {}


def test_an_acknowledged_command_is_not_resent(cmd, link):
    cmd.set_mode(PLANE_MODES["GUIDED"])
    link.sent()
    cmd.on_ack(ML.MAV_CMD_DO_SET_MODE, ACCEPTED)
    link.now += 5.0
    cmd.poll()
    assert link.sent() == []


def test_an_unanswered_command_long_is_resent_with_its_confirmation_counted(cmd, link):
    cmd.set_mode(PLANE_MODES["GUIDED"])
    (first,) = link.sent()
    assert (first.get_type(), first.command, first.confirmation) == ("COMMAND_LONG", ML.MAV_CMD_DO_SET_MODE, 0)
    assert first.param1 == ML.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and first.param2 == PLANE_MODES["GUIDED"]
    link.now += 0.9
    cmd.poll()
    assert link.sent() == []                       # not yet
    link.now += 0.1
    cmd.poll()
    (second,) = link.sent()
    assert second.confirmation == 1 and second.param2 == PLANE_MODES["GUIDED"]
    link.now += 1.0
    cmd.poll()
    assert [m.confirmation for m in link.sent()] == [2]


def test_after_its_retries_an_unanswered_command_is_counted_as_a_timeout(cmd, link):
    cmd.set_mode(PLANE_MODES["GUIDED"])
    for _ in range(5):
        link.now += 1.0
        cmd.poll()
    assert len(link.sent()) == 1 + cmd.retries
    assert cmd.stats.sent["DO_SET_MODE"] == 1 + cmd.retries
    assert cmd.stats.timeouts["DO_SET_MODE"] == 1
    assert cmd.pending == {}


def test_an_unanswered_command_int_is_resent_unchanged(cmd, link):
    first = sent_targets(cmd, link, airspeed=23.0)[SPEED]
    cmd.on_ack(ALTITUDE, ACCEPTED)
    cmd.on_ack(HEADING, ACCEPTED)
    link.now += 1.0
    cmd.poll()
    (again,) = link.sent()
    assert again.command == SPEED
    assert (again.frame, again.param1, again.param2) == (first.frame, first.param1, first.param2)


def test_a_newer_command_of_the_same_number_supersedes_the_pending_one(cmd, link):
    cmd.send_targets(targets(airspeed=20.0), HOME_ALT)
    link.now += 0.5
    cmd.send_targets(targets(airspeed=28.0), HOME_ALT)
    assert cmd.stats.superseded == 3
    assert len(cmd.pending) == 3
    link.sent()
    link.now += 0.6                        # 1.1 s after the first, 0.6 s after the newer
    cmd.poll()
    assert link.sent() == []               # the newer one's timeout counts
    link.now += 0.4
    cmd.poll()
    resent = {m.command: m for m in link.sent()}
    assert resent[SPEED].param2 == pytest.approx(28.0, **FLOAT32)


def test_refusals_in_a_row_count_each_guided_target_and_reset_on_its_accepted(cmd, link):
    for k in range(3):
        cmd.send_targets(targets(), HOME_ALT)
        cmd.on_ack(SPEED, DENIED)              # always refused (an airspeed out of range, say) ...
        cmd.on_ack(ALTITUDE, FAILED if k == 0 else ACCEPTED)
        cmd.on_ack(HEADING, ACCEPTED)          # ... while the others are accepted: it still counts
    assert cmd.refusals_in_a_row == 3
    assert cmd.last_refusal == "GUIDED_CHANGE_SPEED DENIED"
    cmd.send_targets(targets(), HOME_ALT)
    cmd.on_ack(SPEED, ACCEPTED)
    assert cmd.refusals_in_a_row == 0
    cmd.send_targets(targets(), HOME_ALT)
    cmd.on_ack(HEADING, DENIED)
    cmd.on_ack(HEADING, DENIED)                # a second answer to one command counts once
    assert cmd.refusals_in_a_row == 1
    cmd.reset_refusals()
    assert cmd.refusals_in_a_row == 0


def test_a_refused_set_up_command_is_not_a_guided_refusal(cmd, link):
    cmd.set_mode(PLANE_MODES["GUIDED"])
    cmd.on_ack(ML.MAV_CMD_DO_SET_MODE, DENIED)
    assert cmd.refusals_in_a_row == 0
    assert cmd.stats.results[("DO_SET_MODE", "DENIED")] == 1


# -- the set-up queue and cancel ----------------------------------------------------------

def test_queued_commands_of_one_number_go_one_at_a_time(cmd, link):
    cmd.queue_long(INTERVAL, ML.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 100000)
    cmd.queue_long(INTERVAL, ML.MAVLINK_MSG_ID_ATTITUDE, 200000)
    (first,) = link.sent()
    assert (first.command, first.param1, first.param2) == (INTERVAL, ML.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 100000)
    link.now += 0.5
    cmd.poll()
    assert link.sent() == []                       # the second waits for the first's ACK
    cmd.on_ack(INTERVAL, ACCEPTED)
    (second,) = link.sent()
    assert (second.command, second.param1, second.param2) == (INTERVAL, ML.MAVLINK_MSG_ID_ATTITUDE, 200000)
    assert second.confirmation == 0
    assert len(cmd.queue) == 0


def test_queued_commands_of_different_numbers_go_at_once(cmd, link):
    cmd.queue_long(INTERVAL, ML.MAVLINK_MSG_ID_ATTITUDE, 200000)
    cmd.queue_long(ML.MAV_CMD_REQUEST_MESSAGE, ML.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert [m.command for m in link.sent()] == [INTERVAL, ML.MAV_CMD_REQUEST_MESSAGE]


def test_a_queued_command_goes_once_the_previous_one_is_given_up(cmd, link):
    cmd.queue_long(INTERVAL, 33, 100000)
    cmd.queue_long(INTERVAL, 30, 200000)
    link.sent()
    for _ in range(cmd.retries):
        link.now += 1.0
        cmd.poll()
    assert [m.param1 for m in link.sent()] == [33, 33]            # the retries of the first
    link.now += 1.0
    cmd.poll()
    assert cmd.stats.timeouts["SET_MESSAGE_INTERVAL"] == 1
    assert [(m.param1, m.confirmation) for m in link.sent()] == [(30, 0)]


def test_cancel_stops_the_guided_targets_but_not_the_set_up(cmd, link):
    cmd.send_targets(targets(), HOME_ALT)
    cmd.queue_long(INTERVAL, 33, 100000)
    cmd.queue_long(INTERVAL, 30, 200000)
    link.sent()
    cmd.cancel()
    assert set(cmd.pending) == {INTERVAL} and len(cmd.queue) == 1
    link.now += 10.0
    cmd.poll()
    assert [m.command for m in link.sent()] == [INTERVAL], "no GUIDED target is retried after a cancel"
    cmd.on_ack(INTERVAL, ACCEPTED)
    assert [m.param1 for m in link.sent()] == [30], "the stream requests carry on"


def test_stats_count_every_transmission(cmd, link):
    cmd.send_targets(targets(), HOME_ALT)
    link.now += 1.0
    cmd.poll()
    assert cmd.stats.sent == {"GUIDED_CHANGE_SPEED": 2, "GUIDED_CHANGE_ALTITUDE": 2, "GUIDED_CHANGE_HEADING": 2}


# -- the mission upload ---------------------------------------------------------------------

def test_the_upload_starts_with_mission_count(link):
    up = upload(link)
    (m,) = link.sent()
    assert m.get_type() == "MISSION_COUNT"
    assert (m.target_system, m.target_component, m.count) == (1, 1, 3)
    assert m.mission_type == ML.MAV_MISSION_TYPE_MISSION
    assert up.state == "uploading"


def test_a_request_is_answered_with_the_item_as_mission_item_int(link):
    up = upload(link)
    link.sent()
    up.on_request(1)
    (m,) = link.sent()
    it = items()[1]
    assert m.get_type() == "MISSION_ITEM_INT"
    assert (m.target_system, m.target_component, m.seq) == (1, 1, 1)
    assert m.frame == ML.MAV_FRAME_GLOBAL_INT
    assert m.command == it.command
    assert (m.current, m.autocontinue) == (0, 1)
    assert (m.x, m.y) == (round(it.lat * 1e7), round(it.lon * 1e7)) == (408000001, -799000009)
    assert m.z == pytest.approx(700.0, **FLOAT32)
    assert (m.param1, m.param2, m.param3) == (0.0, 0.0, 0.0)
    assert m.param4 == pytest.approx(1.5)
    assert m.mission_type == ML.MAV_MISSION_TYPE_MISSION


def test_the_upload_is_done_on_an_accepted_mission_ack(link):
    up = upload(link)
    for seq in range(3):
        up.on_request(seq)
    link.sent()
    up.on_ack(ML.MAV_MISSION_ACCEPTED)
    assert up.state == "done" and up.error is None
    up.on_request(0)                           # over: nothing more is sent
    link.now += 10.0
    up.poll()
    assert link.sent() == []


def test_with_a_home_the_items_go_out_above_it_and_home_itself_stays_absolute(link):
    """ArduPlane flares at NAV_LAND's height above home when the item is
    relative; an absolute one moves the flare by home's GPS-altitude error."""
    up = upload(link, home_alt=HOME_ALT)
    link.sent()
    sent = {}
    for seq in range(3):
        up.on_request(seq)
        (m,) = link.sent()
        sent[seq] = m
    assert sent[0].frame == ML.MAV_FRAME_GLOBAL_INT and sent[0].z == pytest.approx(380.0, **FLOAT32)
    for seq in (1, 2):
        assert sent[seq].frame == ML.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    assert sent[1].z == pytest.approx(700.0 - HOME_ALT, **FLOAT32)
    assert sent[2].z == pytest.approx(381.0 - HOME_ALT, **FLOAT32)


def test_an_invalid_sequence_ack_during_the_upload_is_not_a_refusal(link):
    """ArduPilot answers an item that came twice (a slow link's retry) with
    MISSION_ACK INVALID_SEQUENCE and asks again for the one it needs."""
    up = upload(link)
    up.on_request(0)
    up.on_request(1)
    up.on_request(1)                            # the retry of the vehicle's request crossed our answer
    up.on_ack(ML.MAV_MISSION_INVALID_SEQUENCE)
    assert up.state == "uploading" and up.error is None and up.out_of_sequence == 1
    up.on_request(2)
    up.on_ack(ML.MAV_MISSION_ACCEPTED)
    assert up.state == "done"


def test_the_upload_fails_on_a_refusal(link):
    up = upload(link)
    up.on_ack(ML.MAV_MISSION_DENIED)
    assert up.state == "failed"
    assert "MAV_MISSION_DENIED" in up.error
    up.on_ack(ML.MAV_MISSION_ACCEPTED)         # a late ACK does not undo it
    assert up.state == "failed"


def test_a_request_for_an_item_it_does_not_have_fails_the_upload(link):
    up = upload(link)
    link.sent()
    up.on_request(3)
    assert up.state == "failed"
    assert link.sent() == []


def test_a_silent_vehicle_gets_mission_count_again_after_timeout(link):
    up = upload(link, timeout_s=1.5, retries=4)
    link.sent()
    link.now += 1.4
    up.poll()
    assert link.sent() == []
    link.now += 0.1
    up.poll()
    assert [m.get_type() for m in link.sent()] == ["MISSION_COUNT"]
    assert up.state == "uploading"


def test_the_upload_fails_after_its_retries(link):
    up = upload(link, timeout_s=1.5, retries=4)
    link.sent()
    for _ in range(4):
        link.now += 1.5
        up.poll()
    assert [m.get_type() for m in link.sent()] == ["MISSION_COUNT"] * 4
    assert up.state == "uploading"
    link.now += 1.5
    up.poll()
    assert up.state == "failed" and "5 tries" in up.error
    assert link.sent() == []


def test_a_request_restarts_the_timeout_and_the_tries(link):
    up = upload(link, timeout_s=1.5, retries=1)
    link.now += 1.5
    up.poll()                                  # one retry used
    link.now += 1.0
    up.on_request(0)
    link.sent()
    link.now += 1.0
    up.poll()
    assert link.sent() == []                   # 1.0 s since the request
    link.now += 0.5
    up.poll()
    assert [m.get_type() for m in link.sent()] == ["MISSION_COUNT"]
    assert up.state == "uploading"


def test_the_vehicle_uploads_with_the_links_configured_patience():
    """A slow link configured with a long ack timeout and more retries gets them
    for the mission upload too; never less than the upload's own defaults."""
    ap = load_airport()
    now = [0.0]
    ears = {}

    def vehicle(name, **link):
        port = free_udp_port()
        ears[name] = connect(f"udpin:127.0.0.1:{port}", 1, 1)       # where its messages arrive
        return MavlinkVehicle(LinkConfig(f"udpout:127.0.0.1:{port}", **link), ap.frame, ap.field_elevation,
                              clock=lambda: now[0])

    def mission_counts(name) -> int:
        return sum(m.get_type() == "MISSION_COUNT" for m in read_messages(ears[name]))

    slow = vehicle("slow", ack_timeout_s=4.0, retries=7)
    fast = vehicle("fast", ack_timeout_s=0.2, retries=0)
    try:
        for v in (slow, fast):
            v.upload_mission(items())
        now[0] = 3.9
        for v in (slow, fast):
            v.poll()
        assert mission_counts("slow") == 1 and mission_counts("fast") == 2     # 1.5 s is the least
        for step in range(1, 40):
            now[0] = 3.9 + step * 4.0
            for v in (slow, fast):
                v.poll()
        assert fast.upload.state == "failed" and "5 tries" in fast.upload.error
        assert slow.upload.state == "failed" and "8 tries" in slow.upload.error
        assert mission_counts("fast") == 5 - 2 and mission_counts("slow") == 8 - 1
    finally:
        for v in (slow, fast):
            v.close()
        for ear in ears.values():
            ear.close()

"""The companion's state machine driven through every state and failsafe by a
vehicle without sockets: the real loop, pilot, planner, ownship and traffic
table, over a link whose mode, heartbeat and answers the test controls (the
aircraft itself flies the targets with the kinematic model)."""
from __future__ import annotations

import math
from collections import deque

import numpy as np
import pytest

from companion import units
from companion.aircraft import ApproachProfile
from companion.autonomy.approach import FINAL_FIXES_M, HANDOVER_LEAD_M, LANDING_ITEM, landing_mission
from companion.app.loop import CompanionLoop, LoopConfig, State
from companion.autonomy.pilot import Landing, PlannerPilot
from companion.link.commander import AutopilotLimits
from companion.link.mavlink import ML
from companion.link.ownship import Ownship
from companion.link.traffic import AdsbReport, TrafficTable
from companion.sorts import make_planner
from companion.types import AircraftState
from sitl.vehicle.kinematic import KinematicAircraft

APPROACH = ApproachProfile.load()
FLAGS = 1 | 2 | 4 | 8 | 128


class Clock:
    def __init__(self):
        self.now = 1000.0

    def __call__(self):
        return self.now


class FakeCommander:
    def __init__(self):
        self.limits = AutopilotLimits()
        self.ack_timeout_s, self.retries = 0.3, 2     # a whole retry cycle under the 2-s wall timeout
        self.refusals_in_a_row = 0
        self.last_refusal = None
        self.last_ack = None
        self.acks = {}
        self.cancels = 0
        self.pending = {}            # answered at once: nothing ever waits for its ACK here

    def cancel(self):
        self.cancels += 1

    def reset_refusals(self):
        self.refusals_in_a_row = 0


class FakeLink:
    """A vehicle the test steers: `advance()` flies one vehicle second (the
    aircraft follows GUIDED targets), reports the position, and ticks."""

    def __init__(self, airport, clock, start: AircraftState, mode="GUIDED"):
        self.airport, self.clock = airport, clock
        self.mode, self.armed = mode, True
        self.landed_state = ML.MAV_LANDED_STATE_IN_AIR
        self.home_alt = airport.field_elevation
        self.wind_en = (0.0, 0.0)
        self.mission_state = None
        self.reboots = 0
        self.current_item = None
        self.item_asked_at = []
        self.restarts_mission = False  # MIS_RESTART = 1: AUTO starts at item 1 whatever is current
        self.ownship = Ownship(airport.frame)
        self.traffic = TrafficTable(airport.frame, airport.field_elevation)
        self.commander = FakeCommander()
        self.aircraft = KinematicAircraft(start)
        self.t = start.t
        self.alive = True              # heartbeats arriving
        self.positions = True          # positions arriving
        self.refuse = False            # every GUIDED target refused
        self.obey_modes = True
        self.hb_wall = None
        self.settled = 0
        self.ticks = deque()
        self.sent, self.modes_asked, self.items, self.texts, self.heartbeats = [], [], [], [], []
        self.reconnects = self.stream_requests = 0
        self._report()

    def _report(self):
        s = self.aircraft.state
        lat, lon, alt = self.airport.frame.to_geodetic(s.east, s.north, s.alt)
        ve, vn, vu = s.ground_velocity(self.wind_en)
        if self.positions:
            self.ownship.on_position(self.t, lat, lon, alt, alt - self.home_alt, vn, ve, -vu)
        if self.alive:
            self.hb_wall = self.clock()
            self.ticks.append(self.t)

    def advance(self, seconds=1.0):
        for _ in range(int(round(seconds))):
            self.aircraft.step(1.0, self.wind_en)
            self.t += 1.0
            self.clock.now += 1.0
            self._report()

    def add_traffic(self, icao, state: AircraftState, tslc=0):
        lat, lon, alt = self.airport.frame.to_geodetic(state.east, state.north, state.alt)
        ve, vn, vu = state.ground_velocity(self.wind_en)
        r = AdsbReport(icao, f"T{icao % 100}", lat, lon, alt, True, math.atan2(ve, vn) % (2 * math.pi),
                       math.hypot(ve, vn), vu, FLAGS, tslc)
        fix = self.ownship.fix
        return self.traffic.ingest(r, self.t, (fix.east, fix.north, fix.alt))

    # the Link protocol
    def poll(self, timeout_s=0.0):
        return 0

    def settle(self, timeout_s):
        self.settled += 1            # nothing goes one message per answer here: there is nothing to wait for

    def heartbeat_age(self):
        return None if self.hb_wall is None else self.clock() - self.hb_wall

    def take_tick(self):
        if not self.ticks:
            return None
        t = self.ticks[-1]
        self.ticks.clear()
        return t

    def wind(self):
        return self.wind_en or (0.0, 0.0)

    def heartbeat(self, system_status):
        self.heartbeats.append(system_status)

    def statustext(self, severity, text):
        self.texts.append(text)

    def request_streams(self):
        self.stream_requests += 1

    def send_targets(self, targets):
        self.sent.append((self.t, self.mode, targets))
        if self.refuse or self.mode != "GUIDED":
            self.commander.refusals_in_a_row += 1
            self.commander.last_refusal = "GUIDED_CHANGE_SPEED FAILED"
            return
        self.commander.refusals_in_a_row = 0
        self.aircraft.set_targets(targets)

    def set_mode(self, name):
        self.modes_asked.append(name)
        if self.obey_modes:
            if name == "AUTO" and self.mode != "AUTO" and self.restarts_mission:
                self.current_item = 1
            self.mode = name

    def set_current_item(self, seq):
        self.items.append(seq)
        self.item_asked_at.append(self.aircraft.state)
        self.current_item = seq

    def mission_current(self):
        return self.current_item

    def set_auto_airspeed(self, tas):
        self.auto_airspeeds = getattr(self, "auto_airspeeds", []) + [tas]

    def upload_mission(self, items):
        self.mission = items
        self.uploads = getattr(self, "uploads", 0) + 1
        self.mission_state = "failed" if self.uploads <= getattr(self, "failing_uploads", 0) else "done"

    def reconnect(self):
        self.reconnects += 1

    def slow_streams(self, t):
        return {}


def arrival(airport, bearing_deg=70.0, distance=5000.0, height_ft=1500.0, t=0.0):
    b = math.radians(bearing_deg)
    return AircraftState(t, distance * math.sin(b), distance * math.cos(b),
                         airport.field_elevation + units.ft_to_m(height_ft), (b + math.pi) % (2 * math.pi),
                         units.kt_to_mps(90))


def on_final(airport, runway="26", distance=1500.0, height_ft=None):
    rw = airport.runway(runway)
    e, n = rw.from_runway(-distance, 0.0)
    h = height_ft if height_ft is not None else units.m_to_ft((distance + 150) * math.tan(math.radians(3)))
    return AircraftState(0.0, float(e), float(n), airport.field_elevation + units.ft_to_m(h), rw.heading,
                         units.kt_to_mps(70))


def make(airport, rules, ctx, start, config=LoopConfig(), mode="GUIDED", planner=None):
    clock = Clock()
    link = FakeLink(airport, clock, start, mode)
    records = []
    planner = planner or make_planner("sorts", ctx)

    def start_flight(runway, state):
        ctx.set_reference_path("OWN", airport.pattern_path(runway, state, rules))
        return PlannerPilot("OWN", planner, ctx.primitives, ctx.params.executor_lead, 1.0,
                            Landing(airport, runway, APPROACH), deadline_s=2.0, planner_errors_fatal=False)
    loop = CompanionLoop(link, clock, airport, start_flight, APPROACH, config, records.append)
    return loop, link, records


def fly(loop, link, seconds):
    loop.step(0)
    for _ in range(int(seconds)):
        link.advance(1.0)
        loop.step(0)


def wall_seconds(loop, link, seconds, heartbeats=False):
    """The wall clock runs on and the vehicle's clock does not: nothing
    arrives, or (`heartbeats`) only heartbeats."""
    for _ in range(int(seconds)):
        link.clock.now += 1.0
        if heartbeats:
            link.hb_wall = link.clock()
        loop.step(0)


def states(records):
    return [r["to"] for r in records if r["type"] == "state"]


def test_connects_engages_in_guided_and_plans_every_20_s(airport, rules, ctx):
    loop, link, records = make(airport, rules, ctx, arrival(airport))
    fly(loop, link, 45)
    assert states(records)[:2] == ["WAITING", "FLYING"]
    assert link.stream_requests == 1
    decisions = [r for r in records if r["type"] == "decision"]
    assert [r["t"] for r in decisions] == [0.0, 20.0, 40.0]
    # targets streamed once per vehicle second, only in GUIDED
    times = [t for t, mode, _ in link.sent]
    assert times == list(np.arange(0.0, 46.0)) and all(m == "GUIDED" for _, m, _ in link.sent)
    assert decisions[0]["scene"]["agents"][0]["id"] == "OWN" and decisions[0]["root"]
    assert link.mission and link.mission[-1].command == ML.MAV_CMD_NAV_LAND
    assert all(h == ML.MAV_STATE_ACTIVE for h in link.heartbeats[-40:])


def test_waits_outside_guided_and_engages_when_the_pilot_selects_it(airport, rules, ctx):
    loop, link, records = make(airport, rules, ctx, arrival(airport), mode="LOITER")
    fly(loop, link, 10)
    assert loop.state is State.WAITING and not link.sent and not link.modes_asked
    link.mode = "GUIDED"
    fly(loop, link, 3)
    assert loop.state is State.FLYING and link.sent


def test_engagement_at_start_asks_for_guided(airport, rules, ctx):
    loop, link, records = make(airport, rules, ctx, arrival(airport), LoopConfig(engage="at_start"),
                               mode="LOITER")
    fly(loop, link, 5)
    assert link.modes_asked == ["GUIDED"] and loop.state is State.FLYING and link.sent
    mode_records = [r for r in records if r["type"] == "mode"]
    assert mode_records[-1]["by"] == "companion"


def test_a_pilots_mode_change_is_never_fought(airport, rules, ctx):
    loop, link, records = make(airport, rules, ctx, arrival(airport))
    fly(loop, link, 25)
    link.mode = "LOITER"                       # the pilot takes over
    n = len(link.sent)
    fly(loop, link, 30)
    assert loop.state is State.STANDBY
    assert len(link.sent) == n, "no targets while standing by"
    assert "GUIDED" not in link.modes_asked, "the companion must not take GUIDED back"
    assert any("STANDBY" in t for t in link.texts)
    link.mode = "GUIDED"                       # re-engaged by the pilot
    fly(loop, link, 3)
    assert loop.state is State.FLYING and len(link.sent) > n
    assert any(r["type"] == "event" and r["what"] == "new pattern from here" for r in records)
    assert states(records)[-2:] == ["STANDBY", "FLYING"]


def test_heartbeat_lost_stops_commands_reconnects_and_resumes(airport, rules, ctx):
    loop, link, records = make(airport, rules, ctx, arrival(airport))
    fly(loop, link, 10)
    link.alive = False
    wall_seconds(loop, link, 12)               # the wall clock runs on, nothing arrives
    assert loop.state is State.FAILSAFE and "heartbeat lost" in loop.failsafe
    assert link.reconnects >= 1 and link.commander.cancels >= 1
    n = len(link.sent)
    assert all(h == ML.MAV_STATE_CRITICAL for h in link.heartbeats[-5:])
    link.alive = True
    fly(loop, link, 3)
    assert loop.state is State.FLYING and len(link.sent) > n
    assert link.stream_requests == 2, "streams asked for again (the autopilot may have rebooted)"
    fs = [r for r in records if r["type"] == "failsafe"]
    assert [r["active"] for r in fs] == [True, False]


@pytest.mark.parametrize("policy, expect", [("resume", State.FLYING), ("standby", State.STANDBY)])
def test_after_a_link_loss_in_loiter_resumes_or_stands_by(airport, rules, ctx, policy, expect):
    loop, link, records = make(airport, rules, ctx, arrival(airport), LoopConfig(after_link_loss=policy))
    fly(loop, link, 10)
    link.alive = False
    wall_seconds(loop, link, 8)
    link.mode = "LOITER"                       # the vehicle's own failsafe held it meanwhile
    link.alive = True
    fly(loop, link, 3)
    assert loop.state is expect
    assert ("GUIDED" in link.modes_asked) == (policy == "resume")


def test_a_second_failsafe_before_guided_is_back_still_resumes_after_the_link_loss(airport, rules, ctx):
    """Seen on the firmware's link cut at 20x: heartbeats back, GUIDED asked
    for and lost, no positions yet, so a second failsafe (no vehicle time);
    then everything is back with the vehicle still held in LOITER: the
    companion resumes as after any link loss, it does not stand by."""
    loop, link, records = make(airport, rules, ctx, arrival(airport))
    fly(loop, link, 10)
    link.alive = False
    wall_seconds(loop, link, 8)
    assert loop.state is State.FAILSAFE
    link.mode, link.obey_modes = "LOITER", False     # the watchdog held it; the GUIDED asked for is lost
    link.alive, link.positions = True, False          # heartbeats again, no positions yet
    wall_seconds(loop, link, 12, heartbeats=True)
    assert loop.state is State.FAILSAFE and "no position or time" in loop.failsafe
    link.positions, link.obey_modes = True, True
    fly(loop, link, 5)
    assert "STANDBY" not in states(records), states(records)
    assert loop.state is State.FLYING and link.mode == "GUIDED"


def test_guided_asked_after_a_long_outage_is_timed_from_the_vehicle_second_it_was_asked_in(airport, rules, ctx):
    """The vehicle flew on (80 s) while the link was down: the request for
    GUIDED is timed from the first second heard again, not from before the
    outage, so an answer one second later is in time."""
    loop, link, records = make(airport, rules, ctx, arrival(airport))
    fly(loop, link, 10)
    link.alive = False
    for _ in range(80):                        # flies on, held in LOITER; nothing arrives
        link.advance(1)
        loop.step(0)
    assert loop.state is State.FAILSAFE
    link.mode, link.obey_modes = "LOITER", False
    link.alive = True
    link.advance(1)
    loop.step(0)
    assert loop.state is State.FLYING and link.modes_asked[-1] == "GUIDED"
    link.mode = "GUIDED"                       # the answer, a second later
    fly(loop, link, 3)
    assert loop.state is State.FLYING and "STANDBY" not in states(records)
    assert [r["by"] for r in records if r["type"] == "mode"][-1] == "companion"


def test_a_mode_asked_for_and_never_reached_stands_by_after_vehicle_and_wall_time(airport, rules, ctx):
    loop, link, records = make(airport, rules, ctx, arrival(airport), LoopConfig(after_link_loss="resume"))
    fly(loop, link, 10)
    link.alive = False
    for _ in range(30):
        link.advance(1)
        loop.step(0)
    link.mode, link.obey_modes = "LOITER", False
    link.alive = True
    fly(loop, link, 4)
    assert loop.state is State.FLYING, "not yet: 5 vehicle seconds have not passed"
    fly(loop, link, 3)
    assert loop.state is State.STANDBY and "did not enter GUIDED" in loop.changes[-1][3]


def test_stale_ownship_means_no_commands_until_fresh(airport, rules, ctx):
    loop, link, records = make(airport, rules, ctx, arrival(airport))
    fly(loop, link, 5)
    link.positions = False
    fly(loop, link, 4)
    assert loop.state is State.FAILSAFE and "ownship" in loop.failsafe
    n = len(link.sent)
    fly(loop, link, 3)
    assert len(link.sent) == n
    link.positions = True
    fly(loop, link, 2)
    assert loop.state is State.FLYING and len(link.sent) > n


class _Broken:
    name = "broken"
    guarded = True
    decision_interval_s = None

    def __init__(self, ctx, slow=False):
        self.ctx, self.slow = ctx, slow

    def decide(self, scene, budget_s=None):
        from companion.sorts import Decision
        if self.slow:
            return Decision(0, 5.0)           # took 5 s: past the 2-s deadline
        raise RuntimeError("the planner broke")


@pytest.mark.parametrize("slow", [False, True])
def test_a_failing_or_late_planner_falls_back_to_the_reference(airport, rules, ctx, slow):
    loop, link, records = make(airport, rules, ctx, arrival(airport), planner=_Broken(ctx, slow))
    fly(loop, link, 25)
    decisions = [r for r in records if r["type"] == "decision"]
    assert len(decisions) == 2 and all(r["fallback"] for r in decisions)
    assert ("deadline" in decisions[0]["fallback"]) == slow
    assert loop.state is State.FLYING and loop.fallbacks == 2 and link.sent
    assert any("fallback" in t for t in link.texts)
    # the fallback is the primitive that best follows the reference (from the
    # latest progress along it, which the context keeps)
    from companion.autonomy.records import scene_from_record
    scene = scene_from_record(decisions[-1]["scene"])
    assert decisions[-1]["action"] == int(np.argmax(ctx.reference_prior(scene.ego, scene.wind_en)[2]))


def test_refused_commands_lead_to_standby_with_a_message(airport, rules, ctx):
    loop, link, records = make(airport, rules, ctx, arrival(airport))
    fly(loop, link, 3)
    link.refuse = True
    fly(loop, link, 5)
    assert loop.state is State.STANDBY
    assert any("refused" in r["why"] for r in records if r["type"] == "state")
    assert any("refused" in t for t in link.texts)
    assert link.modes_asked[-1] == "LOITER", "not left in GUIDED on its last targets"


def assert_the_fix_ahead_was_made_current(airport, link, runway="26"):
    """The item made current at the handover: the first final fix at least
    HANDOVER_LEAD_M ahead of the aircraft (ArduPlane's landing line then starts
    on the centreline), never the NAV_LAND item from 2 km out."""
    rw = airport.runway(runway)
    (seq,), (state,) = link.items[-1:], link.item_asked_at[-1:]
    u, _ = rw.to_runway(state.east, state.north)
    mission = landing_mission(airport, rw, APPROACH)
    assert mission[seq].command == ML.MAV_CMD_NAV_WAYPOINT and seq < LANDING_ITEM
    fix_u = -FINAL_FIXES_M[seq - 1]
    assert fix_u >= u + HANDOVER_LEAD_M, "the fix is ahead of the aircraft"
    assert seq == 1 or -FINAL_FIXES_M[seq - 2] < u + HANDOVER_LEAD_M, "and it is the first one ahead"
    return seq


def test_short_final_hands_over_to_the_auto_landing_then_landed(airport, rules, ctx):
    loop, link, records = make(airport, rules, ctx, on_final(airport, distance=2500))
    fly(loop, link, 3)
    assert loop.state is State.LANDING
    assert len(link.items) == 1 and link.modes_asked == ["AUTO"] and link.mode == "AUTO"
    assert_the_fix_ahead_was_made_current(airport, link)
    assert [r for r in records if r["type"] == "mode"][-1]["by"] == "companion"
    link.landed_state = ML.MAV_LANDED_STATE_ON_GROUND
    link.aircraft.targets = None

    def rolling(speed):
        link.aircraft.state = AircraftState(link.t, link.aircraft.state.east, link.aircraft.state.north,
                                            airport.field_elevation, link.aircraft.state.heading, speed)
        link.aircraft.step = lambda dt, wind: link.aircraft.state
    rolling(1.5)                                                   # on the runway, still rolling
    fly(loop, link, 2)
    assert loop.state is State.LANDING and not loop.done
    rolling(0.2)                                                   # stopped
    fly(loop, link, 2)
    assert loop.state is State.LANDED and loop.done
    assert states(records) == ["WAITING", "FLYING", "LANDING", "LANDED"]


def test_traffic_on_final_makes_the_companion_go_around(airport, rules, ctx):
    loop, link, records = make(airport, rules, ctx, on_final(airport, distance=2500))
    fly(loop, link, 3)
    assert loop.state is State.LANDING
    rw = airport.runway("26")
    e, n = rw.from_runway(-200.0, 0.0)           # opposite direction, on the centreline, same height
    own = link.aircraft.state
    intruder = AircraftState(link.t, float(e), float(n), own.alt, (rw.heading + math.pi) % (2 * math.pi),
                             units.kt_to_mps(70))
    assert link.add_traffic(0xABC123, intruder) == "new"
    fly(loop, link, 2)
    assert loop.pilot.go_arounds == 1 and "GUIDED" in link.modes_asked
    assert loop.state is State.FLYING
    fly(loop, link, 3)
    # the intruder is head-on on the runway heading: the climb-out gives way to the escape, which climbs
    # as the climb-out did, and is not handed back to the AUTO landing while it is flown
    events = [w for _, w in loop.pilot.events]
    gone = max(i for i, w in enumerate(events) if w.startswith("go around"))
    assert any(w.startswith("escape:") and "climbing out" in w for w in events[gone:]), events
    assert not any(w.startswith("short final") for w in events[gone:]) and loop.state is State.FLYING
    t = link.sent[-1][2]
    assert t.climb_rate > 0 and t.altitude > own.alt, "climbing, not landing"
    assert any(r["type"] == "event" and r["what"].startswith("go around") for r in records)


def test_an_auto_landing_refused_goes_around_then_stands_by_the_second_time(airport, rules, ctx):
    loop, link, records = make(airport, rules, ctx, on_final(airport, distance=2500))
    link.obey_modes = False
    fly(loop, link, 12)
    # still in GUIDED on a short final: flying on would hold the last targets, so go around
    assert loop.state is State.FLYING and loop.pilot.climbing_out and loop.pilot.go_arounds == 1
    assert any("did not enter AUTO" in r["why"] for r in records if r["type"] == "state")
    assert link.sent[-1][2].altitude > link.aircraft.state.alt, "climbing out"
    # a second failed handover: stand by, and hand the aircraft to LOITER
    loop.handover_failures = 1
    loop.pilot.climbing_out = False
    loop._go_around(link.t, "the vehicle did not enter AUTO (still GUIDED)")
    assert loop.state is State.STANDBY and link.modes_asked[-1] == "LOITER"


def test_a_pilot_taking_over_the_landing_and_handing_back_is_flown_again(airport, rules, ctx):
    loop, link, records = make(airport, rules, ctx, on_final(airport, distance=2500))
    fly(loop, link, 3)
    assert loop.state is State.LANDING and loop.pilot.handed_over
    link.mode = "LOITER"                     # the pilot takes the landing over ...
    fly(loop, link, 5)
    assert loop.state is State.STANDBY
    link.mode = "GUIDED"                     # ... and gives the aircraft back
    link.items.clear()
    fly(loop, link, 3)
    # the pilot flies again: still on the short final, it hands over anew
    assert states(records)[-3:] == ["STANDBY", "FLYING", "LANDING"]
    assert len(link.items) == 1 and link.modes_asked[-1] == "AUTO"
    assert_the_fix_ahead_was_made_current(airport, link)


def test_an_auto_that_starts_the_mission_over_is_put_back_on_the_fix(airport, rules, ctx):
    """MIS_RESTART = 1: entering AUTO, ArduPlane flies item 1 (3 km out, behind
    the aircraft) whatever was made current; in AUTO the companion makes the
    fix current again, which ArduPlane flies at once."""
    loop, link, records = make(airport, rules, ctx, on_final(airport, distance=2500))
    link.restarts_mission = True
    fly(loop, link, 6)
    assert loop.state is State.LANDING and link.mode == "AUTO"
    assert len(link.items) >= 2 and link.items[-1] == link.items[0] and link.current_item == link.items[0]
    assert any(r["type"] == "event" and "MIS_RESTART" in r["what"] for r in records)


def test_a_mode_change_during_a_failsafe_is_not_overridden(airport, rules, ctx):
    loop, link, records = make(airport, rules, ctx, arrival(airport))
    fly(loop, link, 5)
    link.positions = False
    fly(loop, link, 4)
    assert loop.state is State.FAILSAFE
    link.mode = "FBWA"                       # the pilot took over while the position was stale
    fly(loop, link, 2)
    link.positions = True
    fly(loop, link, 2)
    assert loop.state is State.STANDBY and "GUIDED" not in link.modes_asked


def test_no_vehicle_time_while_heartbeats_go_on_is_a_failsafe_and_asks_for_streams(airport, rules, ctx):
    loop, link, records = make(airport, rules, ctx, arrival(airport))
    fly(loop, link, 5)
    requests = link.stream_requests
    wall_seconds(loop, link, 6, heartbeats=True)    # heartbeats arrive, positions and SYSTEM_TIME do not
    assert loop.state is State.FAILSAFE and "no position or time" in loop.failsafe
    assert link.stream_requests > requests
    fly(loop, link, 2)
    assert loop.state is State.FLYING


def test_no_engagement_on_the_ground(airport, rules, ctx):
    rw = airport.runway("26")
    e, n = rw.from_runway(300.0, 0.0)
    ground = AircraftState(0.0, float(e), float(n), airport.field_elevation + 1.0, rw.heading, 1.0)
    loop, link, records = make(airport, rules, ctx, ground)
    link.landed_state = ML.MAV_LANDED_STATE_ON_GROUND
    link.aircraft.step = lambda dt, wind: link.aircraft.state
    fly(loop, link, 5)
    assert loop.state is State.WAITING and not link.sent


def test_stale_traffic_leaves_the_table_in_flight(airport, rules, ctx):
    loop, link, records = make(airport, rules, ctx, arrival(airport))
    fly(loop, link, 2)
    far = arrival(airport, bearing_deg=250.0, distance=7000.0, t=link.t)
    assert link.add_traffic(0x123456, far) == "new"
    fly(loop, link, 8)
    assert 0x123456 in link.traffic.tracks, "kept between refreshes"
    fly(loop, link, 4)
    assert 0x123456 not in link.traffic.tracks and link.traffic.counts["dropped_stale"] == 1


def test_statustext_is_rate_limited(airport, rules, ctx):
    loop, link, records = make(airport, rules, ctx, arrival(airport))
    for _ in range(10):
        loop.say(ML.MAV_SEVERITY_INFO, "same words")
    assert link.texts.count("same words") == 1
    link.clock.now += 10
    loop.say(ML.MAV_SEVERITY_INFO, "same words")
    assert link.texts.count("same words") == 2


def restarted(airport, rules, ctx, previous, mode, config=LoopConfig(), start=None, t0=100.0):
    """A companion started again on a vehicle already flying (its clock at t0)."""
    start = start or arrival(airport, t=t0)
    loop, link, records = make(airport, rules, ctx, start, config, mode=mode)
    loop.previous = previous
    link.t = t0
    return loop, link, records


@pytest.mark.parametrize("mode, policy, expect, asks", [
    ("LOITER", "resume", State.FLYING, ["GUIDED"]),       # the guided watchdog held it: GUIDED again
    ("GUIDED", "resume", State.FLYING, []),               # back before the watchdog tripped
    ("LOITER", "standby", State.STANDBY, []),
    ("GUIDED", "standby", State.STANDBY, ["LOITER"]),     # not left on the dead process's targets
    ("FBWA", "resume", State.STANDBY, []),                # a pilot has it: the mode is theirs
])
def test_a_restarted_companion_picks_up_the_killed_ones_flight_or_stands_by(airport, rules, ctx, mode, policy,
                                                                             expect, asks):
    from companion.app.loop import PreviousFlight
    previous = PreviousFlight("runs/companion/x", "FLYING", "08", 80.0)     # 08: not what the calm picks
    loop, link, records = restarted(airport, rules, ctx, previous, mode, LoopConfig(after_restart=policy))
    fly(loop, link, 6)
    assert loop.state is expect, loop.changes
    assert link.modes_asked == asks
    restart = [r for r in records if r["type"] == "restart"]
    assert len(restart) == 1 and restart[0]["previous_state"] == "FLYING"
    if expect is State.FLYING:
        assert loop.runway.ident == "08", "the runway the killed process flew to, not a new choice"
        assert [r["runway"] for r in records if r["type"] == "reference"] == ["08"]
        assert link.mission[-1].command == ML.MAV_CMD_NAV_LAND, "the landing mission for that runway uploaded"


def test_a_restart_on_another_flight_of_the_vehicle_is_an_ordinary_start(airport, rules, ctx):
    """The vehicle's clock is behind the killed flight's last second (it
    rebooted, or it is another vehicle on the same link): engage as usual."""
    from companion.app.loop import PreviousFlight
    loop, link, records = restarted(airport, rules, ctx, PreviousFlight("x", "FLYING", "08", 900.0), "LOITER")
    fly(loop, link, 6)
    assert loop.state is State.WAITING and link.modes_asked == []
    assert [r["action"] for r in records if r["type"] == "restart"][0].startswith("none")


def test_a_restart_during_the_auto_landing_watches_the_final_without_a_new_mission(airport, rules, ctx):
    from companion.app.loop import PreviousFlight
    start = on_final(airport, "26", distance=1500.0)
    start = AircraftState(300.0, start.east, start.north, start.alt, start.heading, start.airspeed)
    loop, link, records = restarted(airport, rules, ctx, PreviousFlight("x", "LANDING", "26", 290.0), "AUTO",
                                    start=start, t0=300.0)
    fly(loop, link, 4)
    assert loop.state is State.LANDING and loop.pilot.handed_over
    assert not hasattr(link, "mission"), "the mission on board is being flown: not replaced"
    assert link.modes_asked == []


def test_a_landing_mission_lost_on_the_link_is_uploaded_again_at_once(airport, rules, ctx):
    """Not only at the handover, where a failed upload would cost the approach."""
    loop, link, records = make(airport, rules, ctx, arrival(airport))
    link.failing_uploads = 2
    fly(loop, link, 5)
    assert link.uploads == 3 and link.mission_state == "done" and loop.mission_retries == 2
    events = [r["what"] for r in records if r["type"] == "event"]
    assert events.count("landing mission upload failed: uploading it again") == 2


def test_the_watchdogs_loiter_just_after_the_link_comes_back_in_guided_is_not_a_pilots(airport, rules, ctx):
    """The link back before the vehicle's watchdog tripped (still GUIDED), and
    the watchdog's LOITER a second later: GUIDED again, not STANDBY."""
    loop, link, records = make(airport, rules, ctx, arrival(airport), LoopConfig(after_link_loss="resume"))
    fly(loop, link, 10)
    link.alive = False
    wall_seconds(loop, link, 4)
    assert loop.state is State.FAILSAFE
    link.alive = True
    fly(loop, link, 2)
    assert loop.state is State.FLYING
    link.mode = "LOITER"
    fly(loop, link, 2)
    assert loop.state is State.FLYING and link.modes_asked == ["GUIDED"]


def test_the_watchdogs_loiter_just_after_a_restart_in_guided_is_not_a_pilots(airport, rules, ctx):
    """Restarted while the vehicle was still in GUIDED, its companion-loss
    watchdog (tripped by the killed process's silence) switches to LOITER a
    second later: GUIDED again, not STANDBY. Later, a LOITER is a pilot's."""
    from companion.app.loop import PreviousFlight
    loop, link, records = restarted(airport, rules, ctx, PreviousFlight("x", "FLYING", "26", 90.0), "GUIDED")
    fly(loop, link, 5)
    assert loop.state is State.FLYING and link.modes_asked == []
    link.mode = "LOITER"                       # the watchdog
    fly(loop, link, 2)
    assert loop.state is State.FLYING and link.modes_asked == ["GUIDED"]
    assert any("watchdog" in r["what"] for r in records if r["type"] == "event")
    fly(loop, link, 20)
    link.mode = "LOITER"                       # now someone else's
    fly(loop, link, 2)
    assert loop.state is State.STANDBY


def test_the_gates_go_around_is_told_to_the_ground_station(airport, rules, ctx):
    """Below the stabilised-approach gate off the final: the go-around is the
    companion's own, and the crew hears of it like a missed approach."""
    rw = airport.runway("26")
    e, n = rw.from_runway(-2500.0, 1000.0)
    low = AircraftState(0.0, float(e), float(n), airport.field_elevation + units.ft_to_m(250),
                        (rw.heading + math.pi / 2) % (2 * math.pi), units.kt_to_mps(80))
    loop, link, records = make(airport, rules, ctx, low)
    fly(loop, link, 3)
    events = [r["what"] for r in records if r["type"] == "event"]
    assert any(w.startswith("unstabilised") and w.endswith("go around") for w in events), events
    assert any(t.startswith("SoRTS: unstabilised") for t in link.texts), link.texts


def test_streams_that_slow_down_are_asked_for_again_every_10_s_at_most(airport, rules, ctx):
    """Someone else's REQUEST_DATA_STREAM on the shared port reset the rates:
    the companion asks again, says so, and does not flood the link."""
    loop, link, records = make(airport, rules, ctx, arrival(airport))
    fly(loop, link, 3)
    before = link.stream_requests
    link.slow_streams = lambda t: {"GLOBAL_POSITION_INT": 2.0}
    fly(loop, link, 25)
    assert link.stream_requests - before == 3, "at 0, 10 and 20 s"
    said = [r["what"] for r in records if r["type"] == "event" and r["what"].startswith("streams slowed")]
    assert len(said) == 3 and "GLOBAL_POSITION_INT at 2.0 Hz" in said[0]
    assert loop.state is State.FLYING


def test_a_wind_estimate_that_settles_on_the_other_runway_changes_it_while_far_out(airport, rules, ctx):
    """ArduPlane's wind estimate is near calm at engagement and settles over the
    first minute: 8 km out the companion takes the runway the settled wind
    favours (a new pattern, a new mission); near the field it keeps its runway."""
    from companion.geo import wind_vector
    loop, link, records = make(airport, rules, ctx, arrival(airport, distance=8000.0))
    fly(loop, link, 3)
    assert loop.runway.ident == "26", "calm at engagement: the calm-wind runway"
    uploads = link.uploads
    link.wind_en = wind_vector(math.radians(80.0), units.kt_to_mps(10.0))
    fly(loop, link, 3)
    assert loop.runway.ident == "08" and loop.runway_changes == 1
    assert link.uploads == uploads + 1 and link.mission[-1].command == ML.MAV_CMD_NAV_LAND
    assert any(r["type"] == "event" and r["what"].startswith("runway 08 instead of 26") for r in records)
    assert any("runway 08 instead of 26" in t for t in link.texts)

    near, link2, _ = make(airport, rules, ctx, arrival(airport, distance=3000.0))
    fly(near, link2, 3)
    link2.wind_en = wind_vector(math.radians(80.0), units.kt_to_mps(10.0))
    fly(near, link2, 3)
    assert near.runway.ident == "26" and near.runway_changes == 0, "committed near the field"

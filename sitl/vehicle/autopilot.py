"""The guided autopilot of a simulated aircraft: ArduPlane's modes on PI loops.

Modes (ArduPlane's semantics):
  GUIDED  tracks the companion's targets: airspeed (43000), altitude at a
          climb rate (43001), heading or course with a lateral-acceleration
          limit (43002). Without a heading target it circles the point where
          GUIDED was entered; without an altitude target it holds the entry
          altitude; without an airspeed target it flies the cruise speed.
  LOITER, CIRCLE  circle the entry point at the loiter radius.
  RTL     climb or descend to the RTL altitude, fly home, circle it.
  AUTO    fly the uploaded mission: waypoints, then NAV_LAND: a straight
          final from the previous waypoint (or from where the landing began)
          on the glide slope, flare, touchdown, rollout with brakes and
          nose-wheel steering to a stop, then disarm.
Every mode change clears the guided targets, as ArduPlane's Mode::enter does;
setting the mode it is already in changes nothing.

The inner loops are PI loops on the c172p's FCS commands (bank on
aileron, climb rate on pitch on elevator, airspeed on throttle), plus speed
priority: at full throttle a speed deficit takes back commanded climb, so an
aircraft never trades its airspeed for a climb it cannot make. Their gains
are tuned in degrees, ft/min and knots, the units the gains file states.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

from companion import units
from companion.geo import flat_offset
from companion.units import wrap_pi
from companion.link.mavlink import ML
from companion.types import GuidedTargets, MissionItem

from sitl.vehicle.aircraft_params import AircraftParams
from sitl.vehicle.jsbsim_fdm import Controls, FdmSample

MODES = ("GUIDED", "LOITER", "CIRCLE", "RTL", "AUTO")
HEADING_COURSE, HEADING_HEADING = 0, 1        # MAVLink HEADING_TYPE
NAV_WAYPOINT, NAV_LAND = ML.MAV_CMD_NAV_WAYPOINT, ML.MAV_CMD_NAV_LAND
WAYPOINT_RADIUS = 150.0                       # m, a waypoint counts as reached
ROLLOUT_ELEVATOR = 0.0                        # neutral: back stick at speed lifts it off again
ROLLOUT_BRAKE_FAST = 0.3                      # brake above 12 m/s (full below) ...
# ... and eased off again near the stop, as pilots do: held full to walking pace, JSBSim's
# gear pitched a c172p at 2.7 kt onto its propeller (-115 deg/s in 0.05 s; seed 404)
ROLLOUT_BRAKE_EASE_BELOW = 3.0                # m/s
ROLLOUT_BRAKE_NEAR_STOP = 0.3
# nose wheel per deg/s of yaw rate (the rudder 3/4 of it): without it, gusts on the tail swung
# the nose wider each cycle until the aircraft left the runway
ROLLOUT_YAW_DAMPING = 0.04


def rollout_brake(groundspeed: float, since_touchdown_s: float, delay_s: float) -> float:
    """The toe brakes on the landing roll, as the c172p is braked here:
    none for `delay_s` after touchdown, moderate while fast (braking at 50 kt
    with lift on the wings wheelbarrows it onto its nose), full to walking
    pace, then eased to the stop."""
    if since_touchdown_s <= delay_s:
        return 0.0
    if groundspeed > 12.0:
        return ROLLOUT_BRAKE_FAST
    return 1.0 if groundspeed > ROLLOUT_BRAKE_EASE_BELOW else ROLLOUT_BRAKE_NEAR_STOP


def clip(x, lo, hi):
    return lo if x < lo else hi if x > hi else x


class PI:
    """PI with feed-forward and conditional-integration anti-windup."""

    def __init__(self, kp, ki, lo, hi):
        self.kp, self.ki, self.lo, self.hi, self.i = kp, ki, lo, hi, 0.0

    def __call__(self, err, dt, ff=0.0):
        u = ff + self.kp * err + self.i
        if self.lo < u < self.hi or (u >= self.hi and err < 0) or (u <= self.lo and err > 0):
            self.i += self.ki * err * dt
        return clip(ff + self.kp * err + self.i, self.lo, self.hi)

    def reset(self):
        self.i = 0.0


@dataclass
class GuidedState:
    """The companion's current targets; None = not set since the last mode change."""
    airspeed: float | None = None          # m/s (calibrated, as ArduPlane's EAS)
    airspeed_accel: float = 0.0            # m/s/s, 0 = at once
    altitude: float | None = None          # m MSL
    climb_rate: float = 0.0                # m/s magnitude, 0 = the aircraft's maximum
    rate_reanchored: bool = False          # ArduPlane 4.6+'s 43001: the ramp restarts at the aircraft every loop
    heading: float | None = None           # rad
    heading_type: int = HEADING_COURSE
    lateral_accel: float = 0.0             # m/s^2, 0 = the roll limit


@dataclass
class LandingState:
    start: tuple[float, float]             # local (east, north) the final begins at
    point: tuple[float, float]             # touchdown aim point
    alt: float                             # m MSL of the runway at the aim point
    course: float                          # rad, final approach course
    phase: str = "approach"                # approach | flare | rollout | stopped
    touchdown_t: float | None = None
    flare_pitch: float | None = None       # deg, the flare's pitch target


@dataclass
class Navigation:
    mode: str
    center: tuple[float, float] = (0.0, 0.0)      # loiter centre (local)
    altitude: float = 0.0                          # m MSL held when nothing else says
    mission_index: int = 1
    # ArduPlane's next_wp_crosstrack: a leg flown after a waypoint starts at that waypoint; the first leg
    # after AUTO is entered or an item is made current starts where the aircraft is (Plane::set_next_WP)
    from_waypoint: bool = False
    leg_start: tuple | None = None                 # (east, north, alt MSL) where the leg to the item began
    landing: LandingState | None = None
    events: list = field(default_factory=list)


class GuidedAutopilot:
    """Flies one FDM. `update` is called at the autopilot rate with the
    latest sample and returns the controls for the next FDM steps."""

    def __init__(self, params: AircraftParams, home: tuple[float, float, float],
                 trim: Controls, sample: FdmSample, mode: str = "GUIDED", armed: bool = True):
        self.p = params
        self.home = home                   # (lat, lon, alt MSL) of the field
        self.trim = trim
        self.armed = armed
        self.guided = GuidedState()
        self.mission: list[MissionItem] = []
        self.start_index = 1
        self.mis_restart = 0               # ArduPlane's MIS_RESTART: 1 = AUTO always starts at item 1
        self.airspeed_override: float | None = None    # DO_CHANGE_SPEED, until a mode change
        self._speed_target = sample.cas
        g = params.gains
        self.bank_pi = PI(g.bank_kp, g.bank_ki, -1, 1)
        self.climb_pi = PI(g.climb_kp, g.climb_ki, -8, 12)      # ft/min -> deg of pitch
        self.pitch_pi = PI(g.pitch_kp, g.pitch_ki, -1, 1)
        self.speed_pi = PI(g.speed_kp, g.speed_ki, 0, 1)
        self.theta_trim = math.degrees(sample.pitch)
        self.nav = Navigation(mode)
        self.last_controls = trim
        self.on_ground = sample.wow
        self._enter(mode, sample)

    # -- modes ------------------------------------------------------------------
    @property
    def mode(self) -> str:
        return self.nav.mode

    def set_mode(self, mode: str, sample: FdmSample) -> bool:
        if mode not in MODES:
            return False
        if mode == self.nav.mode:
            return True                    # ArduPlane: same mode, no reset
        if mode == "AUTO" and not self.mission_has_items():
            return False
        self._enter(mode, sample)
        return True

    def _enter(self, mode: str, s: FdmSample) -> None:
        self.guided = GuidedState()        # Mode::enter clears every offboard target
        self.airspeed_override = None
        pos = self.local(s)
        self.nav = Navigation(mode, pos, s.alt, events=self.nav.events)
        if mode == "RTL":
            self.nav.center = self.local_of(self.home[0], self.home[1])
            self.nav.altitude = self.home[2] + self.p.limits.rtl_altitude_agl
        if mode == "AUTO":
            self.nav.mission_index = 1 if self.mis_restart == 1 else self.start_index
        self.nav.events.append((s.t, f"mode {mode}"))

    def mission_has_items(self) -> bool:
        return len(self.mission) > 1

    def set_mission(self, items: list[MissionItem], current: int = 1) -> None:
        """A new mission; `current` is the item AUTO flies first (MISSION_SET_CURRENT)."""
        self.mission = list(items)
        self.start_index = current
        if self.nav.mode == "AUTO":
            self.nav.mission_index = current
            self.nav.landing = None
            self.nav.from_waypoint = False
            self.nav.leg_start = None

    def set_current(self, index: int) -> None:
        """MISSION_SET_CURRENT: the item AUTO flies next (now, if in AUTO),
        from where the aircraft is."""
        self.start_index = index
        if self.nav.mode == "AUTO":
            self.nav.mission_index = index
            self.nav.landing = None
            self.nav.from_waypoint = False
            self.nav.leg_start = None

    def guide_to(self, east: float, north: float, altitude: float, t: float) -> None:
        """A guided waypoint (a ground station's fly-to): in GUIDED, fly to the
        point and loiter there at `altitude`, the offboard targets cleared."""
        self.guided = GuidedState()
        self.nav.center, self.nav.altitude = (east, north), altitude
        self.nav.events.append((t, f"guided to ({east:.0f}, {north:.0f}) at {altitude:.0f} m"))

    def set_targets(self, t: GuidedTargets) -> None:
        """All three targets at once (an in-process controller)."""
        g = self.guided
        g.airspeed, g.airspeed_accel = t.airspeed, 0.0
        g.altitude, g.climb_rate = t.altitude, t.climb_rate
        g.heading, g.heading_type, g.lateral_accel = t.heading, HEADING_HEADING, t.lateral_accel

    @property
    def landing_phase(self) -> str | None:
        return self.nav.landing.phase if self.nav.landing else None

    # -- geometry -----------------------------------------------------------------
    def local_of(self, lat: float, lon: float) -> tuple[float, float]:
        return flat_offset(lat, lon, self.home[0], self.home[1])

    def local(self, s: FdmSample) -> tuple[float, float]:
        return self.local_of(s.lat, s.lon)

    # -- the loop -------------------------------------------------------------------
    def update(self, s: FdmSample, dt: float) -> Controls:
        self.on_ground = s.wow
        if not self.armed:
            c = Controls(throttle=0.0, brake=1.0, flaps=self.last_controls.flaps)
            self.last_controls = c
            return c
        pos = self.local(s)
        nav = self.nav
        lim = self.p.limits
        bank_limit = lim.roll_limit
        speed = self.airspeed_override or lim.airspeed_cruise
        altitude, climb_rate = nav.altitude, lim.max_climb
        flaps = 0.0
        track, use_course = None, True
        if nav.mode == "GUIDED":
            g = self.guided
            if g.airspeed is not None:
                speed = g.airspeed
            if g.altitude is not None:
                altitude = g.altitude
                climb_rate = g.climb_rate if g.climb_rate > 0 else lim.max_climb
                if g.rate_reanchored and g.climb_rate > 0:
                    # ModeGuided::update_target_altitude (4.6+): the demand is the aircraft's own altitude
                    # +- rate x dt, so the capture sees centimetres of error and hardly climbs
                    altitude = clip(g.altitude, s.alt - g.climb_rate * dt, s.alt + g.climb_rate * dt)
            if g.heading is not None:
                track, use_course = g.heading, g.heading_type == HEADING_COURSE
                if g.lateral_accel > 0:
                    bank_limit = min(bank_limit, math.atan(g.lateral_accel / units.G))
            else:
                track = self._loiter_course(pos, nav.center, lim.loiter_radius)
        elif nav.mode in ("LOITER", "CIRCLE"):
            track = self._loiter_course(pos, nav.center, lim.loiter_radius)
        elif nav.mode == "RTL":
            d = math.dist(pos, nav.center)
            track = (self._loiter_course(pos, nav.center, lim.loiter_radius)
                     if d < 2 * lim.loiter_radius else self._course_to(pos, nav.center))
        elif nav.mode == "AUTO":
            return self._auto(s, pos, dt)
        return self._fly(s, dt, speed, altitude, climb_rate, track, use_course, bank_limit, flaps)

    # -- AUTO -------------------------------------------------------------------------
    def _auto(self, s: FdmSample, pos, dt) -> Controls:
        nav, lim = self.nav, self.p.limits
        while nav.mission_index < len(self.mission):
            item = self.mission[nav.mission_index]
            target = self.local_of(item.lat, item.lon)
            if item.command == NAV_LAND:
                if nav.landing is None:
                    nav.landing = self._begin_landing(pos, item, nav.mission_index)
                    nav.events.append((s.t, "landing: final approach"))
                return self._land(s, pos, dt)
            if item.command == NAV_WAYPOINT:
                if math.dist(pos, target) < WAYPOINT_RADIUS:
                    nav.mission_index += 1
                    nav.from_waypoint = True
                    nav.leg_start = (*target, item.alt)
                    nav.events.append((s.t, f"waypoint {item.seq} reached"))
                    continue
                if nav.leg_start is None:
                    nav.leg_start = (*pos, s.alt)
                # ArduPlane's glide between waypoints (set_target_altitude_proportion): the height
                # demand slopes from the leg's start to the waypoint's altitude with the distance flown
                e0, n0, alt0 = nav.leg_start
                leg = max(math.dist((e0, n0), target), 1.0)
                done = clip(1.0 - math.dist(pos, target) / leg, 0.0, 1.0)
                return self._fly(s, dt, self.airspeed_override or lim.airspeed_cruise, alt0 + (item.alt - alt0) * done,
                                 lim.max_climb, self._course_to(pos, target), True, lim.roll_limit, 0.0)
            nav.mission_index += 1                 # items we do not fly are skipped
        last = self.mission[-1] if self.mission else None   # mission over: circle its end
        centre = self.local_of(last.lat, last.lon) if last else nav.center
        alt = last.alt if last else nav.altitude
        return self._fly(s, dt, lim.airspeed_cruise, alt, lim.max_climb,
                         self._loiter_course(pos, centre, lim.loiter_radius), True, lim.roll_limit, 0.0)

    def _begin_landing(self, pos, item: MissionItem, index: int) -> LandingState:
        """The landing line, as ArduPlane draws it (AP_Landing_Slope: from
        prev_WP_loc to the landing point): from the waypoint before it when
        the mission got here by itself, from where the aircraft is when the
        landing item was made current."""
        point = self.local_of(item.lat, item.lon)
        start = pos
        prev = self.mission[index - 1] if index > 1 else None
        if prev is not None and prev.command == NAV_WAYPOINT and self.nav.from_waypoint:
            start = self.local_of(prev.lat, prev.lon)
        course = math.atan2(point[0] - start[0], point[1] - start[1]) % (2 * math.pi)
        return LandingState(start, point, item.alt, course)

    def _land(self, s: FdmSample, pos, dt) -> Controls:
        L, lp, lim, ap = self.nav.landing, self.p.landing, self.p.limits, self.p.approach
        along = (math.sin(L.course), math.cos(L.course))
        de, dn = pos[0] - L.point[0], pos[1] - L.point[1]
        to_go = -(de * along[0] + dn * along[1])             # m before the aim point
        xtrack = de * along[1] - dn * along[0]               # m right of the centreline
        correction = -math.atan(xtrack / 150.0) * (0.6 if L.phase == "approach" else 0.3)
        course = (L.course + correction) % (2 * math.pi)
        wheel_height = s.alt - self.p.cg_height - L.alt
        if L.phase == "approach" and s.wow:
            L.phase = "rollout"
        if L.phase == "approach" and wheel_height < lp.flare_height:
            L.phase = "flare"
            self.nav.events.append((s.t, "landing: flare"))
        if L.phase == "approach":
            path_alt = L.alt + self.p.cg_height + max(to_go, 0.0) * math.tan(ap.glide_slope)
            flaps = lp.flaps if (s.cas < lp.flap_speed and to_go < 6000) else 0.0
            vs_ff = -s.groundspeed * math.tan(ap.glide_slope)
            return self._fly(s, dt, ap.approach_speed, path_alt, lim.max_descent, course, True,
                             lim.roll_limit, flaps, climb_ff=vs_ff, capture=0.08)
        if L.phase == "flare":
            if s.wow_mains:
                L.phase, L.touchdown_t = "rollout", s.t
                self.nav.events.append((s.t, "landing: touchdown"))
            else:            # decrab: rudder aligns the nose, the bank loop holds the track
                # the flare: raise the nose at a steady rate to the flare attitude
                if L.flare_pitch is None:
                    L.flare_pitch = math.degrees(s.pitch)
                L.flare_pitch = min(L.flare_pitch + math.degrees(lp.flare_pitch_rate) * dt,
                                    math.degrees(lp.flare_pitch))
                c = self._fly(s, dt, ap.approach_speed, None, lim.max_descent, course, True,
                              math.radians(10), lp.flaps, throttle=0.0, pitch_cmd=L.flare_pitch)
                align = math.degrees(wrap_pi(L.course - s.yaw))
                c = replace(c, rudder=clip(-0.06 * align, -1, 1))
                self.last_controls = c
                return c
        if L.touchdown_t is None:
            L.touchdown_t = s.t
        # on the ground: idle, nose wheel down, steer back onto the centreline, brake.
        # In the c172p a positive nose-wheel command turns right, a positive rudder left.
        wanted = L.course - math.atan(xtrack / 40.0)
        heading_err = math.degrees(wrap_pi(wanted - s.yaw))
        authority = min(1.0, 8.0 / max(s.groundspeed, 1.0))     # gentle nose wheel when fast
        yaw_rate = math.degrees(s.r)
        steer = clip((0.08 * heading_err - ROLLOUT_YAW_DAMPING * yaw_rate) * authority, -1, 1)
        # flaps up and moderate brakes until slow (swept over ten winds, 0-10 kt crosswind):
        # braking at 50 kt with lift on the wings wheelbarrows the c172p onto its nose
        brake = rollout_brake(s.groundspeed, s.t - L.touchdown_t, lp.brake_delay_s)
        elevator = ROLLOUT_ELEVATOR
        if L.phase != "stopped" and s.groundspeed < lp.stopped_speed:
            L.phase = "stopped"
            self.armed = False                      # LAND_DISARMDELAY
            self.nav.events.append((s.t, "landing: stopped, disarmed"))
        rudder = clip(-0.06 * heading_err + 0.75 * ROLLOUT_YAW_DAMPING * yaw_rate, -1, 1)
        # wings level on the wheels (aileron into the wind, as a pilot holds it): with the
        # aileron neutral a crosswind gust lifted the upwind wing, put the aircraft on one
        # main wheel and its nose wheel and pitched it onto the propeller (`sitl landings
        # --turbulence moderate --seeds 20`: 11 nose strikes in 200 landings before, none after)
        c = Controls(aileron=self._aileron(s, dt, 0.0), elevator=elevator, rudder=rudder, throttle=0.0, flaps=0.0,
                     brake=brake, steer=steer)
        self.last_controls = c
        return c

    def _aileron(self, s: FdmSample, dt: float, bank_cmd_deg: float, ff: float = 0.0) -> float:
        """The bank loop: bank error on aileron, damped by the roll rate."""
        return clip(self.bank_pi(bank_cmd_deg - math.degrees(s.roll), dt, ff=ff)
                    - self.p.gains.roll_damping * math.degrees(s.p), -1, 1)

    # -- navigation helpers -----------------------------------------------------------
    @staticmethod
    def _course_to(pos, target) -> float:
        return math.atan2(target[0] - pos[0], target[1] - pos[1]) % (2 * math.pi)

    @staticmethod
    def _loiter_course(pos, centre, radius, clockwise: bool = True) -> float:
        """Course onto and around a circle: tangent plus a correction toward the
        circle that grows with the radial error."""
        de, dn = pos[0] - centre[0], pos[1] - centre[1]
        d = math.hypot(de, dn)
        if d < 1.0:
            return 0.0
        radial = math.atan2(de, dn)
        sign = 1.0 if clockwise else -1.0
        err = clip((d - radius) / radius, -1.0, 3.0)
        return (radial + sign * (math.pi / 2 + math.atan(2.0 * err))) % (2 * math.pi)

    # -- inner loops --------------------------------------------------------------------
    def _fly(self, s: FdmSample, dt: float, speed: float, altitude: float | None,
             climb_rate: float, track: float | None, use_course: bool, bank_limit: float,
             flaps: float, throttle: float | None = None, climb_ff: float = 0.0,
             capture: float | None = None, pitch_cmd: float | None = None) -> Controls:
        g, lim, tr = self.p.gains, self.p.limits, self.trim
        # lateral: heading (or course) error -> bank -> aileron
        if track is None:
            bank_cmd = 0.0
        else:
            measured = s.course if (use_course and s.groundspeed > 5.0) else s.yaw
            err = math.degrees(wrap_pi(track - measured))
            bank_cmd = clip(g.heading_to_bank * err, -math.degrees(bank_limit), math.degrees(bank_limit))
        aileron = self._aileron(s, dt, bank_cmd, ff=tr.aileron)
        rudder = clip(tr.rudder - g.yaw_damping * math.degrees(s.beta), -1, 1)
        # speed target, slewed at the commanded acceleration
        accel = self.guided.airspeed_accel if self.nav.mode == "GUIDED" else 0.0
        speed = clip(speed, lim.airspeed_min, lim.airspeed_max)
        if accel > 0:
            step = accel * dt
            self._speed_target += clip(speed - self._speed_target, -step, step)
        else:
            self._speed_target = speed
        speed_err_kt = units.mps_to_kt(self._speed_target - s.cas)
        # vertical: altitude capture -> climb rate -> pitch -> elevator
        vs_max = min(climb_rate, lim.max_climb)
        vs_min = -min(climb_rate, lim.max_descent)
        if altitude is None:
            vs_cmd = climb_ff
        else:
            k = capture if capture is not None else units.fpm_to_mps(g.altitude_capture) / units.FT_M
            vs_cmd = clip(climb_ff + k * (altitude - s.alt), vs_min, vs_max)
        vs_cmd_fpm = units.mps_to_fpm(vs_cmd)
        saturated = self.last_controls.throttle >= 0.99
        if saturated and speed_err_kt > 2.0:               # speed priority at full throttle
            vs_cmd_fpm -= g.speed_priority * (speed_err_kt - 2.0)
        if throttle == 0.0 and altitude is not None and speed_err_kt < -5.0:
            vs_cmd_fpm -= g.speed_priority * (-speed_err_kt - 5.0)
        if pitch_cmd is None:
            theta_cmd = self.theta_trim + self.climb_pi(vs_cmd_fpm - units.mps_to_fpm(s.climb), dt)
        else:
            theta_cmd = pitch_cmd
        elevator = clip(-self.pitch_pi(theta_cmd - math.degrees(s.pitch), dt)
                        + g.pitch_damping * s.q, -1, 1)
        if throttle is None:
            throttle = self.speed_pi(speed_err_kt, dt, ff=tr.throttle + g.climb_throttle * vs_cmd_fpm)
        c = Controls(aileron, elevator, rudder, throttle, flaps)
        self.last_controls = c
        return c

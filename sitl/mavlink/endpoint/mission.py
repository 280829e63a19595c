"""The mission protocol: an upload item by item (with ArduPilot's resends),
the download, the current item, clearing."""
from __future__ import annotations

import time

from companion.link.mavlink import ML
from companion.types import MissionItem
from sitl.mavlink.endpoint.config import ACCEPTED, DENIED, Upload, finite, log
from sitl.vehicle.autopilot import NAV_LAND, NAV_WAYPOINT


class Mission:
    """The endpoint's missions (a part of VehicleEndpoint, over its state)."""

    def _on_MISSION_COUNT(self, msg, peer) -> None:
        if msg.mission_type != ML.MAV_MISSION_TYPE_MISSION:
            self.mav.mission_ack_send(peer[0], peer[1], ML.MAV_MISSION_UNSUPPORTED, msg.mission_type)
            return
        if msg.count == 0:
            self.vehicle.autopilot.set_mission([])
            self.mav.mission_ack_send(peer[0], peer[1], ML.MAV_MISSION_ACCEPTED, 0)
            return
        if msg.count > 700:
            self.mav.mission_ack_send(peer[0], peer[1], ML.MAV_MISSION_NO_SPACE, 0)
            return
        self._upload = Upload(msg.count, [], peer)
        self._request_next_item()

    def _request_next_item(self) -> None:
        up = self._upload
        self.mav.mission_request_int_send(up.peer[0], up.peer[1], len(up.items), 0)
        up.next_request_wall = time.monotonic() + 1.0

    def _resend_mission_request(self) -> None:
        up = self._upload
        if up is None or time.monotonic() < up.next_request_wall:
            return
        up.retries += 1
        if up.retries > 5:
            log.warning("%s: mission upload abandoned at item %d of %d", self.vehicle.id,
                        len(up.items), up.count)
            self.mav.mission_ack_send(up.peer[0], up.peer[1], ML.MAV_MISSION_OPERATION_CANCELLED, 0)
            self._upload = None
            return
        self._request_next_item()

    def _mission_item(self, msg, peer, scale: float) -> None:
        if msg.current == 2:
            self._guided_waypoint(msg, peer, scale)
            return
        up = self._upload
        if up is None or peer != up.peer:
            return
        if msg.seq != len(up.items):
            self._request_next_item()                 # out of order: ask again for the one we need
            return
        ack = self._check_item(msg, scale)
        if ack != ML.MAV_MISSION_ACCEPTED:
            self.mav.mission_ack_send(peer[0], peer[1], ack, 0)
            self._upload = None
            return
        lat, lon = msg.x / scale, msg.y / scale
        if msg.frame in (ML.MAV_FRAME_GLOBAL_RELATIVE_ALT, ML.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
            alt = self._home[2] + msg.z
        else:
            alt = msg.z
        up.items.append(MissionItem(msg.seq, msg.command, lat, lon, alt,
                                    (msg.param1, msg.param2, msg.param3, msg.param4)))
        if len(up.items) == up.count:
            self.vehicle.autopilot.set_mission(up.items)
            self._upload = None
            self.mav.mission_ack_send(peer[0], peer[1], ML.MAV_MISSION_ACCEPTED, 0)
            log.info("%s: mission of %d items accepted", self.vehicle.id, up.count)
        else:
            self._request_next_item()

    def _check_item(self, msg, scale: float) -> int:
        if msg.frame not in (ML.MAV_FRAME_GLOBAL, ML.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                             ML.MAV_FRAME_GLOBAL_INT, ML.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                             ML.MAV_FRAME_MISSION):
            return ML.MAV_MISSION_UNSUPPORTED_FRAME
        if msg.seq == 0:
            return ML.MAV_MISSION_ACCEPTED                  # item 0 is home, as in ArduPilot
        if msg.command in (NAV_WAYPOINT, NAV_LAND):
            if not finite(msg.x, msg.y, msg.z):
                return ML.MAV_MISSION_INVALID_PARAM5_X
            lat, lon = msg.x / scale, msg.y / scale
            if not (-90 <= lat <= 90 and -180 <= lon <= 180) or (lat == 0 and lon == 0):
                return ML.MAV_MISSION_INVALID_PARAM5_X
            if not -1000 < msg.z < 20000:
                return ML.MAV_MISSION_INVALID_PARAM7
        return ML.MAV_MISSION_ACCEPTED

    def _on_MISSION_ITEM_INT(self, msg, peer) -> None:
        self._mission_item(msg, peer, 1e7)

    def _on_MISSION_ITEM(self, msg, peer) -> None:
        self._mission_item(msg, peer, 1.0)

    def _on_MISSION_REQUEST_LIST(self, msg, peer) -> None:
        self.mav.mission_count_send(peer[0], peer[1], len(self.vehicle.autopilot.mission), 0)

    def _on_MISSION_REQUEST_INT(self, msg, peer) -> None:
        items = self.vehicle.autopilot.mission
        if 0 <= msg.seq < len(items):
            it = items[msg.seq]
            pr = tuple(it.params) + (0.0,) * (4 - len(it.params))
            self.mav.mission_item_int_send(peer[0], peer[1], it.seq, ML.MAV_FRAME_GLOBAL_INT,
                                           it.command, 0, 1, *pr[:4], int(round(it.lat * 1e7)),
                                           int(round(it.lon * 1e7)), it.alt, 0)

    _on_MISSION_REQUEST = _on_MISSION_REQUEST_INT

    def _set_current(self, seq) -> int:
        ap = self.vehicle.autopilot
        if not finite(seq) or seq != int(seq) or not 1 <= int(seq) < len(ap.mission):
            return DENIED
        ap.set_current(int(seq))
        return ACCEPTED

    def _cmd_DO_SET_MISSION_CURRENT(self, frame, p, peer) -> int:
        return self._set_current(p[0])

    def _on_MISSION_SET_CURRENT(self, msg, peer) -> None:
        if self._set_current(msg.seq) == ACCEPTED:
            self.mav.mission_current_send(msg.seq)

    def _on_MISSION_CLEAR_ALL(self, msg, peer) -> None:
        self.vehicle.autopilot.set_mission([])
        self.mav.mission_ack_send(peer[0], peer[1], ML.MAV_MISSION_ACCEPTED, 0)

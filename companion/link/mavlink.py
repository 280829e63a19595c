"""The one way this project opens a MAVLink link: pymavlink, MAVLink 2,
the ardupilotmega dialect, explicit ids, robust parsing.

pymavlink frames MAVLink 1 unless MAVLINK20 is in the environment before
its first import, and defaults to ids 255/0 (pymavlink's mavutil):
import mavutil from here, never directly.
"""
from __future__ import annotations

import os
import socket

os.environ["MAVLINK20"] = "1"
os.environ.setdefault("MAVLINK_DIALECT", "ardupilotmega")

from pymavlink import mavutil  # noqa: E402

from ..errors import CompanionError

mavutil.set_dialect("ardupilotmega")
ML = mavutil.mavlink

# ArduPlane's flight modes (HEARTBEAT.custom_mode) as the dialect's tools name them
PLANE_MODES: dict[str, int] = mavutil.mode_mapping_byname(ML.MAV_TYPE_FIXED_WING)
PLANE_MODE_NAMES: dict[int, str] = mavutil.mode_mapping_bynumber(ML.MAV_TYPE_FIXED_WING)

_SOCK_DGRAM = socket.SOCK_DGRAM
URL_FORMS = ("udpin:HOST:PORT", "udpout:HOST:PORT", "tcp:HOST:PORT", "tcpin:HOST:PORT",
             "/dev/ttyX,BAUD")


class LinkError(CompanionError, RuntimeError):
    """A MAVLink connection could not be opened."""


def free_udp_port(host: str = "127.0.0.1") -> int:
    """A UDP port nobody uses now on `host` (for loopback links)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def validate_url(url: str) -> None:
    """A LinkError naming what is wrong with a MAVLink URL (see URL_FORMS);
    nothing is opened."""
    if not isinstance(url, str) or not url:
        raise LinkError(f"a MAVLink URL is needed ({', '.join(URL_FORMS)})")
    kind = url.split(":", 1)[0]
    if ":" in url and kind not in ("udpin", "udpout", "udp", "tcp", "tcpin", "udpbcast"):
        raise LinkError(f"unknown MAVLink URL {url!r}: use one of {', '.join(URL_FORMS)}")
    if ":" in url and kind != "/dev":
        parts = url.split(":")
        if len(parts) != 3 or not parts[2].isdigit() or not 0 <= int(parts[2]) <= 65535:
            raise LinkError(f"MAVLink URL {url!r}: expected {kind}:HOST:PORT")
        try:                  # a bad host would otherwise fail (slowly) at every send
            socket.getaddrinfo(parts[1], int(parts[2]))
        except (socket.gaierror, UnicodeError) as exc:
            raise LinkError(f"MAVLink URL {url!r}: cannot resolve host {parts[1]!r} ({exc})") from None


def connect(url: str, source_system: int, source_component: int, **kwargs):
    """Open a pymavlink connection for a URL (see URL_FORMS). Malformed input
    becomes BAD_DATA messages instead of exceptions."""
    validate_url(url)
    try:
        conn = mavutil.mavlink_connection(url, source_system=source_system,
                                          source_component=source_component,
                                          dialect="ardupilotmega", autoreconnect=True, **kwargs)
    except OSError as exc:
        raise LinkError(f"cannot open MAVLink link {url!r}: {exc.strerror or exc}") from None
    except Exception as exc:     # pymavlink raises bare Exceptions for bad URLs
        raise LinkError(f"cannot open MAVLink link {url!r}: {exc}") from None
    conn.robust_parsing = True
    conn.mav.robust_parsing = True
    port = getattr(conn, "port", None)
    if port is not None and getattr(port, "type", None) == _SOCK_DGRAM:
        try:                                  # room for bursts while the sim is busy stepping
            port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        except OSError:
            pass
    return conn


def read_messages(conn, limit: int = 1000) -> list:
    """Every message waiting on the link (BAD_DATA included), at most `limit`.

    On UDP each datagram is parsed on its own: MAVLink frames never span
    datagrams, and a garbage datagram that declares a long frame must not
    swallow the good frames of the next ones (pymavlink's stream parser
    would, and then stay out of step for many frames)."""
    out: list = []
    datagrams = hasattr(conn, "port") and getattr(conn.port, "type", None) == _SOCK_DGRAM
    if not datagrams:
        while len(out) < limit:
            msg = conn.recv_msg()
            if msg is None:
                break
            out.append(msg)
        return out
    mav = conn.mav
    while len(out) < limit:
        data = conn.recv()
        if not data:
            break
        mav.buf, mav.buf_index = bytearray(), 0
        mav.expected_length, mav.have_prefix_error = ML.HEADER_LEN_V1 + 2, False
        try:
            msgs = mav.parse_buffer(data) or []
        except Exception as exc:          # pymavlink's own error types vary by version
            msgs = [ML.MAVLink_bad_data(bytearray(data), f"unparseable datagram: {exc}")]
        if not msgs and data:
            msgs = [ML.MAVLink_bad_data(bytearray(data), "incomplete frame in datagram")]
        for m in msgs:
            if m.get_type() != "BAD_DATA":
                conn.post_message(m)
            out.append(m)
    return out

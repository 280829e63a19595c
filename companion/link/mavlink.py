"""The one way this project opens a MAVLink link: pymavlink, MAVLink 2,
the ardupilotmega dialect, explicit ids, robust parsing.

pymavlink frames MAVLink 1 unless MAVLINK20 is in the environment before
its first import, and defaults to ids 255/0 (research/mavlink.md 1.1, 6):
import mavutil from here, never directly.
"""
from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"
os.environ.setdefault("MAVLINK_DIALECT", "ardupilotmega")

from pymavlink import mavutil  # noqa: E402

mavutil.set_dialect("ardupilotmega")
ML = mavutil.mavlink

URL_FORMS = ("udpin:HOST:PORT", "udpout:HOST:PORT", "tcp:HOST:PORT", "tcpin:HOST:PORT",
             "/dev/ttyX,BAUD")


class LinkError(RuntimeError):
    """A MAVLink connection could not be opened."""


def connect(url: str, source_system: int, source_component: int, **kwargs):
    """Open a pymavlink connection for a URL (see URL_FORMS). Malformed input
    becomes BAD_DATA messages instead of exceptions."""
    if not isinstance(url, str) or not url:
        raise LinkError(f"a MAVLink URL is needed ({', '.join(URL_FORMS)})")
    kind = url.split(":", 1)[0]
    if ":" in url and kind not in ("udpin", "udpout", "udp", "tcp", "tcpin", "udpbcast"):
        raise LinkError(f"unknown MAVLink URL {url!r}: use one of {', '.join(URL_FORMS)}")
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
    return conn

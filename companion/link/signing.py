"""MAVLink 2 message signing (the MAVLink signing spec, as ArduPilot and
MAVProxy do it): a 32-byte secret key shared by the companion and the
autopilot, a 48-bit timestamp in 10-us units since 2015-01-01 that must
only go up on each link, and the first 6 bytes of SHA-256(key + message).

The key lives in a file of 64 hex digits, readable by its owner only (the
key is what lets a radio command the aircraft). `companion keygen` writes
one: random, or SHA-256 of a passphrase, the key MAVProxy's `signing setup
PASSPHRASE` derives, so both ends can be given the same words. The last
timestamp used is kept in a file beside the key, so a restarted companion
starts above it and nothing it sent before can be replayed as new.

With a key, unsigned messages are refused (RADIO_STATUS excepted: radios
inject it unsigned), as ArduPilot does on a signed link.
"""
from __future__ import annotations

import hashlib
import os
import secrets
import stat
import time
from pathlib import Path

from .mavlink import ML, LinkError

EPOCH_2015 = 1420070400
UNSIGNED_ALLOWED = (ML.MAVLINK_MSG_ID_RADIO_STATUS,)
SAVE_EVERY_S = 10.0            # the timestamp is written this often (and at close)
RESTART_MARGIN = 100 * 1000 * 60   # a restart starts at least 1 min (in 10-us units) above the last saved


def now_timestamp() -> int:
    return int((max(time.time(), EPOCH_2015) - EPOCH_2015) * 100_000)


def key_from_passphrase(passphrase: str) -> bytes:
    """MAVProxy's `signing setup PASSPHRASE` key."""
    return hashlib.sha256(passphrase.encode("utf-8")).digest()


def load_key(path: Path) -> bytes:
    """The 32-byte key from a file of 64 hex digits that only its owner can read."""
    path = Path(path)
    try:
        mode = path.stat().st_mode
        text = path.read_text(encoding="ascii").strip()
    except FileNotFoundError:
        raise LinkError(f"signing key {path}: no such file (companion keygen {path} writes one)") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise LinkError(f"signing key {path}: cannot read it ({exc})") from None
    if mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise LinkError(f"signing key {path}: readable by others (mode {stat.S_IMODE(mode):o}); "
                        f"chmod 600 {path}")
    try:
        key = bytes.fromhex(text)
    except ValueError:
        key = b""
    if len(key) != 32:
        raise LinkError(f"signing key {path}: expected 64 hex digits (32 bytes), got {len(text)} characters")
    return key


def write_key(path: Path, key: bytes) -> None:
    """A new key file, mode 600 from its first byte (never over an existing one)."""
    path = Path(path)
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except FileExistsError:
        raise LinkError(f"{path} exists: a key is not overwritten (remove it first)") from None
    except OSError as exc:
        raise LinkError(f"cannot write {path}: {exc.strerror or exc}") from None
    with os.fdopen(fd, "w") as fh:
        fh.write(key.hex() + "\n")


def new_key(passphrase: str | None = None) -> bytes:
    return key_from_passphrase(passphrase) if passphrase else secrets.token_bytes(32)


class TimestampStore:
    """The last signing timestamp used with a key, kept beside it."""

    def __init__(self, key_path: Path, clock=time.monotonic):
        self.path = Path(str(key_path) + ".timestamp")
        self.clock = clock
        self._saved_at = -float("inf")

    def last(self) -> int | None:
        try:
            return int(self.path.read_text().strip())
        except (FileNotFoundError, ValueError):
            return None

    def initial(self) -> int:
        """Now, or above the last one saved if the clock says otherwise (a
        companion computer without a real-time clock boots in the past)."""
        last = self.last()
        return max(now_timestamp(), (last + RESTART_MARGIN) if last is not None else 0)

    def save(self, timestamp: int, force: bool = False) -> None:
        now = self.clock()
        if not force and now - self._saved_at < SAVE_EVERY_S:
            return
        self._saved_at = now
        tmp = self.path.with_suffix(".tmp")
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
            with os.fdopen(fd, "w") as fh:
                fh.write(f"{int(timestamp)}\n")
            tmp.replace(self.path)
        except OSError:
            pass                 # a read-only medium: signing still works, replay protection is weaker


def allow_unsigned(mav, msg_id: int) -> bool:
    return msg_id in UNSIGNED_ALLOWED


# One signing stream, whatever the number of reconnections: pymavlink gives every setup_signing a
# new link id unless told one, and ArduPilot keeps a table of 16 streams for all its channels and never
# prunes it (MAVLINK_MAX_SIGNING_STREAMS): after ~15 link losses in one boot it would refuse everything
# the companion sends. The timestamps (TimestampStore, above) keep rising across reconnections.
LINK_ID = 1


def sign(conn, key: bytes, initial_timestamp: int, link_id: int = LINK_ID) -> None:
    """Sign everything `conn` sends and refuse what arrives unsigned."""
    conn.setup_signing(key, sign_outgoing=True, allow_unsigned_callback=allow_unsigned,
                       initial_timestamp=initial_timestamp, link_id=link_id)


def counts(conn) -> dict:
    """Signed messages accepted, bad signatures (wrong key, replayed or old
    timestamps) and unsigned messages refused, on this connection."""
    s = conn.mav.signing
    return {"signed_ok": s.goodsig_count, "bad_signature": s.badsig_count,
            "unsigned_refused": max(s.reject_count - s.badsig_count, 0)}

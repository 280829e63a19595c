"""What the sitl commands share: argument types, the backend options, the
planners by name and the `--autopilot` firmware lookup."""
from __future__ import annotations

import argparse
from pathlib import Path

from companion.errors import UsageError
from sitl.experiments.backends import BACKENDS
from sitl.experiments.config import PILOTS
from sitl.vehicle.aircraft_params import AircraftParams

PLANNERS = ("sorts", "ablation", "daa", *PILOTS)
SOCIAL = ("sorts", "ablation")          # the planners that use the social module
MAX_RANGE = 10_000


def agent_counts(text: str) -> list[int]:
    return int_list(text, 2, "agent counts of 2 or more, like 2 or 2-5 or 2,3")


def int_list(text: str, minimum: int = 1, what: str = "agent counts like 2 or 2-5 or 2,3") -> list[int]:
    bad = argparse.ArgumentTypeError(f"expected {what}, got {text!r}")
    out = []
    try:
        for part in text.split(","):
            if "-" in part:
                lo, hi = part.split("-", 1)
                if int(hi) - int(lo) > MAX_RANGE:     # checked before the range is built
                    raise UsageError(part)
                out.extend(range(int(lo), int(hi) + 1))
            else:
                out.append(int(part))
    except ValueError:
        raise bad from None
    if not out or any(n < minimum for n in out):
        raise bad
    return out


def index_list(text: str) -> list[int]:
    return int_list(text, 0, "primitive indices like 0,140 or 0-6")


def planner_list(text: str) -> list[str]:
    names = [p.strip() for p in text.split(",") if p.strip()]
    bad = [p for p in names if p not in PLANNERS]
    if not names or bad:
        raise argparse.ArgumentTypeError(f"planner must be one of {', '.join(PLANNERS)} "
                                         f"(comma-separated for several), got {text!r}")
    return names


def mix(text: str) -> tuple[str, ...]:
    """'sorts:1,pattern:3' -> ('sorts', 'pattern', 'pattern', 'pattern')."""
    bad = argparse.ArgumentTypeError(f"expected a mix like sorts:1,pattern:3 (planners {', '.join(PLANNERS)}), "
                                     f"got {text!r}")
    roles: list[str] = []
    for part in text.split(","):
        name, _, count = part.strip().partition(":")
        if name not in PLANNERS or not count.strip().isdigit() or int(count) < 1 or name in roles:
            raise bad
        roles += [name] * int(count)
    if len(roles) < 2:
        raise argparse.ArgumentTypeError(f"a mix needs at least 2 agents, got {text!r}")
    return tuple(roles)


def backend_args(p, what: str) -> None:
    p.add_argument("--backend", choices=BACKENDS, default="local",
                   help=f"where the {what} run: local (this machine's processes, --jobs of them) or ray "
                        "(Ray tasks: a local Ray instance of --jobs CPUs, or the cluster at --address); "
                        "the output is the same for the same seed")
    p.add_argument("--address", metavar="ADDR",
                   help="--backend ray: the cluster's head HOST:PORT, ray://HOST:PORT, or auto (the "
                        "cluster this machine is part of)")


def check_backend(args) -> None:
    """Refuse a backend choice before any set-up work."""
    if args.address is not None and args.backend != "ray":
        raise UsageError("--address is for --backend ray")


def firmware_binary(text: str, aircraft: AircraftParams) -> Path | None:
    """An `--autopilot` of the sitl commands: None for the SITL's own, the
    firmware's binary for arduplane[:PATH] (found and executable, and the
    aircraft file holding the firmware's [arduplane] section)."""
    from sitl.scenario import parse_autopilot
    autopilot, binary = parse_autopilot(text, lambda why: UsageError(f"--autopilot: {why}"))
    if autopilot != "arduplane":
        return None
    if aircraft.arduplane is None:
        raise UsageError(f"--autopilot {text}: {aircraft.source} has no [arduplane] section "
                         "(the firmware's parameter files)")
    from sitl.arduplane.firmware import find_binary
    return find_binary(binary)

"""`sitl relay / link-sweep`: a bad link between the SITL and a companion, and the companion flown through each."""
from __future__ import annotations

import json
import time
from pathlib import Path

from companion.airspace.airport import DEFAULT_PATTERN_RULES
from companion.app.cli_util import fraction, port_number, positive_float, seconds_upto
from companion.errors import UsageError
from companion.sorts import DEFAULT_SORTS_PARAMS
from sitl.mavlink.relay import MAX_DELAY_S
from sitl.scenario import DEFAULT_SCENARIO



def add_parsers(sub) -> None:
    rl = sub.add_parser("relay", help="a bad UDP link between the SITL and a companion: loss, delay, jitter, "
                                      "duplication, reordering, outages")
    rl.add_argument("--listen", type=port_number, required=True, metavar="PORT",
                    help="where the SITL sends (sitl run --endpoint udpout:127.0.0.1:PORT)")
    rl.add_argument("--forward", type=port_number, required=True, metavar="PORT",
                    help="where the companion listens (companion run --connect udpin:127.0.0.1:PORT)")
    rl.add_argument("--loss", type=fraction, default=0.0, help="probability a datagram is lost (each way)")
    rl.add_argument("--delay", type=seconds_upto(MAX_DELAY_S), default=0.0, metavar="S", help="added latency (each way)")
    rl.add_argument("--jitter", type=seconds_upto(MAX_DELAY_S), default=0.0, metavar="S", help="plus a uniform 0..S")
    rl.add_argument("--duplicate", type=fraction, default=0.0, help="probability a datagram is sent twice")
    rl.add_argument("--reorder", type=fraction, default=0.0, help="probability one is held back 50 ms")
    rl.add_argument("--outage-every", type=positive_float, metavar="S", help="cut the link every S seconds ...")
    rl.add_argument("--outage-for", type=positive_float, default=10.0, metavar="S",
                    help="... for this long (default 10)")
    rl.add_argument("--seed", type=int, default=0)
    rl.add_argument("--duration", type=positive_float, metavar="S", help="stop after S seconds (default: until Ctrl-C)")
    rl.set_defaults(run=cmd_relay)
    ls = sub.add_parser("link-sweep", help="the companion flown through each link impairment, several flights "
                                           "each: landing rate and closest approach")
    ls.add_argument("--scenario", type=Path, default=DEFAULT_SCENARIO)
    ls.add_argument("--flights", type=int, default=3, help="flights per impairment (seeds SEED..SEED+N-1)")
    ls.add_argument("--seed", type=int, default=1)
    ls.add_argument("--speedup", type=float, default=8.0, help="the SITL's pace (no lockstep)")
    ls.add_argument("--cases", help="comma-separated impairment names (default: all; see docs/figures.md)")
    ls.add_argument("--max-wall", type=positive_float, default=600.0, metavar="S", help="give up on a flight after S s")
    ls.add_argument("--out", type=Path, default=Path("runs/link-sweep"))
    ls.set_defaults(run=cmd_link_sweep)


def cmd_relay(args) -> int:
    import signal
    from dataclasses import asdict

    from sitl.mavlink.relay import Impairment, UdpRelay
    imp = Impairment(args.loss, args.delay, args.jitter, args.duplicate, args.reorder, seed=args.seed)
    if args.outage_every is not None and not args.outage_every > args.outage_for:
        raise UsageError(f"--outage-every ({args.outage_every:g} s) must be longer than --outage-for "
                         f"({args.outage_for:g} s)")
    if args.listen == args.forward:
        raise UsageError(f"--listen and --forward are both port {args.listen}: the relay would send to itself")
    relay = UdpRelay(args.listen, args.forward)
    try:
        relay.start()
    except OSError as exc:
        raise UsageError(f"cannot listen on UDP port {args.listen}: {exc.strerror or exc}") from None
    relay.impair(imp)
    stop = {"now": False}
    previous = signal.signal(signal.SIGTERM, lambda *a: stop.update(now=True))
    print(f"relay: 127.0.0.1:{relay.listen_port} -> 127.0.0.1:{args.forward}; {imp}", flush=True)
    t0 = time.monotonic()
    next_cut = t0 + args.outage_every if args.outage_every else None
    try:
        while not stop["now"] and (args.duration is None or time.monotonic() - t0 < args.duration):
            if next_cut is not None and time.monotonic() >= next_cut:
                relay.cut(args.outage_for)
                next_cut += args.outage_every
            time.sleep(0.05)
    except KeyboardInterrupt:
        pass
    finally:
        relay.stop()
        signal.signal(signal.SIGTERM, previous)
    print(json.dumps(asdict(relay.stats)), flush=True)
    return 0


def cmd_link_sweep(args) -> int:
    from companion.app.costmap_cache import cached_map
    from sitl.experiments.link_sweep import CASES, sweep, table
    from sitl.scenario import load_scenario
    if not 1 <= args.flights <= 1000:
        raise UsageError(f"--flights must be within 1..1000, got {args.flights}")
    if not 0 < args.speedup <= 100:
        raise UsageError(f"--speedup must be within (0, 100], got {args.speedup:g}")
    cases = CASES
    if args.cases:
        names = [n.strip() for n in args.cases.split(",")]
        unknown = [n for n in names if n not in {c.name for c in CASES}]
        if unknown:
            raise UsageError(f"--cases: unknown {unknown}; the impairments are: "
                             + "; ".join(c.name for c in CASES))
        cases = tuple(c for c in CASES if c.name in names)
    scenario = load_scenario(args.scenario)            # a bad file refused before any flight
    costmap = cached_map(scenario.airport.source, DEFAULT_PATTERN_RULES, DEFAULT_SORTS_PARAMS).resolve()
    out = args.out.resolve()
    flights = sweep(cases, args.scenario.resolve(), list(range(args.seed, args.seed + args.flights)),
                    args.speedup, out, costmap, args.max_wall)
    out.mkdir(parents=True, exist_ok=True)
    (out / "flights.jsonl").write_text("".join(json.dumps(f) + "\n" for f in flights))
    text = table(flights, args.speedup)
    (out / "table.md").write_text(text)
    print(text, end="")
    return 0

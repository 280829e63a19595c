"""`sitl link-sweep`'s impairments and table (the flights themselves are the
CI flights (g), (l) and the sweep docs/figures.md reports)."""
from __future__ import annotations

from sitl.experiments.link_sweep import CASES, LinkCase, table


def test_delays_are_vehicle_seconds_scaled_to_the_pace_and_every_case_is_named_once():
    imp = LinkCase("x", loss=0.3, delay_s=0.5, jitter_s=0.1).impairment(speedup=8, seed=4)
    assert (imp.loss, imp.delay_s, imp.jitter_s, imp.seed) == (0.3, 0.5 / 8, 0.1 / 8, 4)
    assert len({c.name for c in CASES}) == len(CASES) and CASES[0].name == "clean"
    outage = next(c for c in CASES if c.outage_s)
    assert 0 < outage.outage_first_s < outage.outage_every_s


def test_the_table_gives_the_landing_rate_with_its_interval_and_the_worst_approach():
    def flight(case, landed, sep, **kw):
        return dict({"case": case, "landed": landed, "min_separation_m": sep, "los_s": 0, "nmac_s": 0,
                     "go_arounds": 1, "outages": 0, "failsafes": 0, "watchdog_trips": 0, "unanswered": 0}, **kw)
    flights = [flight("clean", True, 900.0), flight("clean", True, 450.0),
               flight("30 % loss", True, 700.0, unanswered=3), flight("30 % loss", False, None)]
    text = table(flights, 8)
    assert "| clean | 2 | 100 % [34, 100] | 450 m | 0 / 0 | 2 | 0, 0 | 0 | 0 |" in text
    assert "| 30 % loss | 2 | 50 % [9, 91] | 700 m | 0 / 0 | 2 | 0, 0 | 0 | 3 |" in text
    assert "8x real time" in text

"""`sitl compare RUN_A RUN_B`: two planners (or worlds, or settings) on the
same self-play episodes, paired.

Self-play draws an episode's spawns and wind from (seed, episode), the
same for every planner, so episode k of run A and episode k of run B are
the same situation. The comparison pairs them:

* the difference in agent success (B − A) with a 95 % interval from a
  seeded bootstrap over episodes (agents of one episode fly together and
  are not independent, so episodes, not agents, are resampled);
* an exact sign test over the episodes where the two runs landed a
  different number of agents (the p-value of "no difference"); episodes
  that came out the same say nothing about which is better;
* the same for NMAC and loss of separation.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from ..errors import SitlError

ALPHA = 0.05
RATES = {"success": lambda a: a["outcome"] == "success", "los": lambda a: bool(a["los"]),
         "nmac": lambda a: bool(a["nmac"])}


class CompareError(SitlError, ValueError):
    """Two runs that cannot be paired."""


def load_run(folder: Path) -> tuple[dict, dict[int, dict]]:
    from .run_folder import RunFolderError, read_episode_lines
    folder = Path(folder)
    try:
        summary = json.loads((folder / "summary.json").read_text())
        lines = read_episode_lines(folder)
    except RunFolderError as exc:
        raise CompareError(str(exc)) from None
    except FileNotFoundError as exc:
        raise CompareError(f"{folder}: not a self-play run ({Path(exc.filename).name} missing)") from None
    except json.JSONDecodeError as exc:
        raise CompareError(f"{folder}/summary.json: not JSON ({exc.msg})") from None
    except UnicodeDecodeError:
        raise CompareError(f"{folder}: summary.json or its episodes are not text") from None
    if not isinstance(summary, dict):
        raise CompareError(f"{folder}/summary.json: not a run summary (a JSON object)")
    episodes = {}
    for i, line in enumerate(lines, 1):
        try:
            e = json.loads(line)
        except json.JSONDecodeError:
            if i == len(lines):
                break                       # a run killed mid-write: its last line
            raise CompareError(f"{folder}/episodes.jsonl: line {i} is not JSON") from None
        if not isinstance(e, dict) or not isinstance(e.get("episode"), int) or not isinstance(e.get("agents"), list):
            raise CompareError(f"{folder}/episodes.jsonl: line {i} is not an episode record "
                               f"(an episode number and its agents)")
        episodes[int(e["episode"])] = e
    return summary, episodes


def sign_test(wins: int, losses: int) -> float:
    """Two-sided exact binomial p-value of wins vs losses under p = 1/2."""
    n = wins + losses
    if n == 0:
        return 1.0
    k = min(wins, losses)
    tail = sum(math.comb(n, i) for i in range(k + 1)) / 2 ** n
    return min(1.0, 2.0 * tail)


def compare(a_dir: Path, b_dir: Path, resamples: int = 10000, seed: int = 0,
            agents: tuple[str, ...] | None = None) -> dict:
    """`agents` (e.g. A2, A3, A4): only those aircraft of each episode, as the
    pilots of a mixed run against the same pilots of an all-pilot run."""
    sa, ea = load_run(a_dir)
    sb, eb = load_run(b_dir)
    label_a, label_b = _label(sa, a_dir), _label(sb, b_dir)
    if agents:
        ea, eb = _only(ea, agents, a_dir), _only(eb, agents, b_dir)
        label_a, label_b = (f"{x}, {','.join(agents)}" for x in (label_a, label_b))
    return compare_episodes(sa, ea, sb, eb, label_a, label_b, resamples, seed)


def _only(episodes: dict[int, dict], agents: tuple[str, ...], folder: Path) -> dict[int, dict]:
    out = {}
    for k, e in episodes.items():
        kept = [a for a in e["agents"] if a.get("id") in agents]
        if len(kept) != len(agents):
            missing = sorted(set(agents) - {a.get("id") for a in kept})
            raise CompareError(f"{folder}: episode {k} has no agent {', '.join(missing)} "
                               f"(it flew {', '.join(str(a.get('id')) for a in e['agents'])})")
        out[k] = {**e, "agents": kept}
    return out


def compare_episodes(sa: dict, ea: dict[int, dict], sb: dict, eb: dict[int, dict], label_a: str, label_b: str,
                     resamples: int = 10000, seed: int = 0) -> dict:
    """The paired comparison of two runs held in memory (summary, episodes by number)."""
    if sa.get("seed") != sb.get("seed"):
        raise CompareError(f"the runs have different seeds ({sa.get('seed')} and {sb.get('seed')}): "
                           "their episodes are different situations")
    common = sorted(set(ea) & set(eb))
    if not common:
        raise CompareError("the runs share no episode")
    for k in common:
        if len(ea[k]["agents"]) != len(eb[k]["agents"]):
            raise CompareError(f"episode {k}: {len(ea[k]['agents'])} agents in one run, "
                               f"{len(eb[k]['agents'])} in the other")
    rng = np.random.default_rng(seed)
    out = {"a": label_a, "b": label_b, "seed": sa.get("seed"), "episodes": len(common),
           "agent_flights": sum(len(ea[k]["agents"]) for k in common), "rates": {}}
    picks = rng.integers(0, len(common), size=(resamples, len(common)))
    for name, hit in RATES.items():
        ka = np.array([sum(hit(x) for x in ea[k]["agents"]) for k in common], dtype=float)
        kb = np.array([sum(hit(x) for x in eb[k]["agents"]) for k in common], dtype=float)
        n = np.array([len(ea[k]["agents"]) for k in common], dtype=float)
        diff = (kb.sum() - ka.sum()) / n.sum()
        boot = (kb[picks].sum(axis=1) - ka[picks].sum(axis=1)) / n[picks].sum(axis=1)
        lo, hi = np.percentile(boot, [2.5, 97.5])
        wins, losses = int((kb > ka).sum()), int((kb < ka).sum())
        p = sign_test(wins, losses)
        out["rates"][name] = {"a": round(ka.sum() / n.sum(), 4), "b": round(kb.sum() / n.sum(), 4),
                              "difference": round(float(diff), 4), "ci95": [round(float(lo), 4), round(float(hi), 4)],
                              "episodes_b_higher": wins, "episodes_a_higher": losses, "p_value": round(p, 4),
                              "significant": p < ALPHA}
    return out


def attach_versus_sorts(runs: list[tuple[dict, dict[int, dict]]], resamples: int = 10000) -> None:
    """Each run's paired difference from SoRTS (the learned model's row, or
    else the first SoRTS row) of the same agent count, seed and world, kept
    in its summary as `versus_sorts` (rates: the run minus SoRTS)."""
    def key(s):
        return s.get("agents"), s.get("seed"), s.get("world"), s.get("turbulence")
    refs: dict = {}
    for s, e in runs:
        if s.get("planner") == "sorts" and not s.get("mix"):
            if key(s) not in refs or s.get("social") == "learned":
                refs[key(s)] = (s, e)
    for s, e in runs:
        ref = refs.get(key(s))
        if ref is None or ref[0] is s or s.get("mix"):
            continue
        try:
            r = compare_episodes(ref[0], ref[1], s, e, "sorts", s.get("planner", "?"), resamples)
        except CompareError:
            continue                   # not the same episodes: nothing to pair
        s["versus_sorts"] = {"social": ref[0].get("social"), "episodes": r["episodes"], **r["rates"]}


def _label(summary: dict, folder: Path) -> str:
    return f"{summary.get('planner', '?')} ({summary.get('world', '?')}, {Path(folder).name})"


def _p(p: float) -> str:
    return "< 0.0001" if p < 1e-4 else f"{p:.3g}"


def table(result: dict) -> str:
    lines = [f"A = {result['a']}, B = {result['b']}: seed {result['seed']}, {result['episodes']} paired episodes, "
             f"{result['agent_flights']} agent flights each", "",
             "| rate | A | B | B − A [95 %] | episodes B higher / A higher | p (sign test) | |",
             "|---|---|---|---|---|---|---|"]
    for name, r in result["rates"].items():
        lo, hi = r["ci95"]
        lines.append(f"| {name} | {100 * r['a']:.1f} % | {100 * r['b']:.1f} % | "
                     f"{100 * r['difference']:+.1f} [{100 * lo:+.1f}, {100 * hi:+.1f}] | "
                     f"{r['episodes_b_higher']} / {r['episodes_a_higher']} | {_p(r['p_value'])} | "
                     f"{'significant' if r['significant'] else 'not significant'} at {ALPHA:g} |")
    return "\n".join(lines) + "\n"

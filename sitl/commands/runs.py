"""`sitl compare / table / archive`: finished self-play runs: compared, merged into a table, archived."""
from __future__ import annotations

import json
from pathlib import Path

from companion.app.cli_util import aircraft_ids
from companion.errors import UsageError



def add_parsers(sub) -> None:
    cp = sub.add_parser("compare", help="two self-play runs of the same seed, paired episode by episode: "
                                        "the difference in success, LoS and NMAC, its interval and p-value")
    cp.add_argument("a", type=Path, help="run folder A (summary.json, episodes.jsonl)")
    cp.add_argument("b", type=Path, help="run folder B")
    cp.add_argument("--resamples", type=int, default=10000, help="bootstrap resamples over episodes")
    cp.add_argument("--agents", metavar="A2,A3,...", type=aircraft_ids,
                    help="pair only these aircraft of every episode (e.g. the pilots A2-A4 of a mixed run "
                         "against the same pilots of an all-pilot run)")
    cp.add_argument("--out", type=Path, help="also write the table (and FILE.json) here")
    cp.set_defaults(run=cmd_compare)
    ar = sub.add_parser("archive", help="finished self-play runs kept small for a repository: summary, "
                                        "manifest and episodes without their tracks, gzipped")
    ar.add_argument("runs", type=Path, nargs="+", help="run folders (summary.json, run.json, episodes.jsonl)")
    ar.add_argument("--into", type=Path, required=True, help="folder the archives go in, one per run")
    ar.set_defaults(run=cmd_archive)
    tb = sub.add_parser("table", help="merge summary.json files into the paper-layout table")
    tb.add_argument("summaries", type=Path, nargs="+", help="summary.json files or run folders")
    tb.add_argument("--out", type=Path, help="write the table here (default: print it)")
    tb.add_argument("--plot", type=Path, metavar="PNG",
                    help="also draw success, NMAC and well clear against the number of agents, with intervals")
    tb.set_defaults(run=cmd_table)


def cmd_compare(args) -> int:
    from sitl.experiments.compare import compare, table
    if not 100 <= args.resamples <= 1_000_000:
        raise UsageError(f"--resamples must be within 100..1000000, got {args.resamples}")
    result = compare(args.a, args.b, args.resamples, agents=args.agents)
    text = table(result)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text)
        args.out.with_suffix(".json").write_text(json.dumps(result, indent=2) + "\n")
    print(text, end="")
    return 0


def cmd_table(args) -> int:
    from sitl.experiments.compare import attach_versus_sorts
    from sitl.experiments.report import table_markdown
    from sitl.experiments.run_folder import ARCHIVE
    from sitl.experiments.compare import load_run
    summaries, paired = [], []
    for p in args.summaries:
        f = p / "summary.json" if p.is_dir() else p
        try:
            summaries.append(json.loads(f.read_text()))
        except FileNotFoundError:
            raise UsageError(f"{f}: no such summary file") from None
        except json.JSONDecodeError as exc:
            raise UsageError(f"{f}: not valid JSON ({exc})") from None
        except UnicodeDecodeError:
            raise UsageError(f"{f}: not a text file (a JSON summary expected)") from None
        if not isinstance(summaries[-1], dict) or "planner" not in summaries[-1] or "agents" not in summaries[-1]:
            raise UsageError(f"{f}: not a self-play run summary (a JSON object with its planner and agents)")
        if (f.parent / "episodes.jsonl").exists() or (f.parent / ARCHIVE).exists():   # episodes to pair
            paired.append((summaries[-1], load_run(f.parent)[1]))
    attach_versus_sorts(paired)
    try:
        text = table_markdown(summaries)
    except KeyError as exc:
        raise UsageError(f"a summary has no {exc.args[0]!r}: written by another version of `sitl selfplay`? "
                         f"(flown again, or --resume'd, it is written anew)") from None
    if args.plot:
        from companion.app.plotting import picture_path
        from sitl.experiments.report import plot_rates
        plot = picture_path(args.plot, "rates.png")
        plot.parent.mkdir(parents=True, exist_ok=True)
        plot_rates(summaries, plot)
    if args.out:
        args.out.write_text(text)
    else:
        print(text, end="")
    return 0


def cmd_archive(args) -> int:
    from sitl.experiments.run_folder import archive_run
    for run in args.runs:
        dest = archive_run(run, args.into)
        size = sum(f.stat().st_size for f in dest.iterdir())
        print(f"{run} -> {dest} ({size / 1000:.0f} kB)")
    return 0

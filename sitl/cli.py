"""The `sitl` command: the simulator and its experiments. Each sub-command
lives in sitl/commands/ and adds its own parser; this module only parses
and runs the one asked for."""
from __future__ import annotations

import argparse
import sys

from companion.app.cli_util import run_main, setup_logging
from sitl.commands import MODULES


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="sitl", description="SoRTS simulator and experiments")
    ap.add_argument("-v", "--verbose", action="store_true")
    sub = ap.add_subparsers(dest="command", required=True)
    for module in MODULES:
        module.add_parsers(sub)
    return ap


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    setup_logging(args.verbose)
    return run_main("sitl", lambda: args.run(args), args.verbose)


if __name__ == "__main__":
    sys.exit(main())

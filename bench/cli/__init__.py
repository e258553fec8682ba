"""The ``bench`` command: run campaigns, serve the emulator, monitor a bus, replay a recorded log.

A thin parser over the layers, as cantools' subparsers are: each module of this package adds its group of
commands (``add_parser``) and holds their ``cmd_*`` functions; this one assembles them, sets up logging
(``-v``) and turns the project's own errors into one line and exit code 2.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

# isort: off
from bench.cli.exiting import exit_with  # first: its atexit handler must run after every other module's

# isort: on
from bench.cli import bus, certificate, faults, fit, offline, rig_tools, run, shipped
from bench.cli.common import EXIT_ERROR, OneLineParser, ReaderMayLeave, one_line
from bench.errors import BenchError
from drivers.devices import EdsError
from drivers.errors import DeviceError
from drivers.logs import logging_to_stderr
from drivers.yamlconfig import ConfigError


def entry() -> None:
    """The console command ``bench``: :func:`main`, ended without the interpreter's teardown
    (:mod:`bench.cli.exiting`)."""
    raise exit_with(main())


def main(argv: Sequence[str] | None = None) -> int:
    streams = sys.stdout, sys.stderr
    sys.stdout, sys.stderr = ReaderMayLeave(sys.stdout), ReaderMayLeave(sys.stderr)
    try:
        return _main(list(sys.argv[1:] if argv is None else argv))
    finally:
        sys.stdout, sys.stderr = streams


def _main(argv: list[str]) -> int:
    if argv[:1] == ["emulate"]:  # every option after it is the emulator's, --help and -v included
        return bus.emulate(argv[1:])
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "command", None):
        parser.print_help()
        return EXIT_ERROR
    try:
        with logging_to_stderr(getattr(args, "verbose", 0)):
            return int(args.func(args))
    except (ConfigError, BenchError, DeviceError, EdsError) as error:
        print(f"bench: {one_line(error)}", file=sys.stderr)
        return EXIT_ERROR


def build_parser() -> argparse.ArgumentParser:
    """``bench`` and its commands, in the order ``bench --help`` lists them."""
    parser = OneLineParser(
        prog="bench", description="HIL test bench for a DDVC rotary vane steering gear over CAN."
    )
    sub = parser.add_subparsers(dest="command")
    for commands in (run, certificate, bus, rig_tools, faults, offline, fit, shipped):
        commands.add_parser(sub)
    return parser

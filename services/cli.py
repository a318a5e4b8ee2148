"""The one `gearmon` command line.

Each subcommand lives in its own module, exposing ``configure(parser)`` (adds its arguments) and
``run(args) -> int`` (does the work and returns the exit code). Only the module of the subcommand
being run is imported, so ``gearmon arl`` does not pay for importing zenoh or rerun.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from services.errors import UsageError

# name -> (module, one-line summary). The order is the order `gearmon --help` lists them in.
COMMANDS: dict[str, tuple[str, str]] = {
    "up": ("services.nodes.up", "all-in-one: router, simulator with a developing crack, monitor, recorder, viewer"),
    "params": ("services.tools.params", "the model's parameters with value, unit and register status"),
    "modes": ("services.tools.modes", "natural frequencies of the mean-stiffness gear system"),
    "simulate": ("services.tools.simulate", "simulate the gearbox and write the signals to an .npz file"),
    "arl": ("services.tools.arl", "average run length of a control chart (or the limit for a target ARL0)"),
    "chart": ("services.tools.chart", "run a control chart over numbers read from stdin"),
    "study": ("services.tools.study", "reproduce the paper end to end and write a report"),
    "signature": ("services.tools.signature", "write the crack-signature detector preset from the model"),
    "router": ("services.nodes.router", "run a Zenoh router in-process"),
    "sim": ("services.nodes.sim", "publish simulated gearbox acceleration over Zenoh"),
    "ingest": ("services.nodes.ingest", "publish a measurement file (CSV, WAV, npy/npz, mat) as live sensors over Zenoh"),
    "monitor": ("services.nodes.monitor", "window the stream, update control charts, publish alarms"),
    "alarms": ("services.nodes.alarms", "print alarms as JSON lines (reference subscriber)"),
    "record": ("services.nodes.record", "record Zenoh traffic to an MCAP file"),
    "recover": ("services.tools.recover", "rewrite a truncated MCAP file into a valid, indexed one"),
    "replay": ("services.nodes.replay", "republish a recorded MCAP file onto Zenoh"),
    "analyze": ("services.tools.analyze", "run the diagnostics offline on a recording or a measurement file"),
    "baseline": ("services.tools.baseline", "learn one baseline from several healthy measurement files (phase I pooled)"),
    "inspect": ("services.tools.inspect", "print channels, counts, time span and gaps of an MCAP file"),
    "view": ("services.nodes.view", "live view in Rerun (from Zenoh or an MCAP file)"),
}


class CliParser(argparse.ArgumentParser):
    """argparse that reports a bad argument as one clear line and exit code 2."""

    def error(self, message: str) -> None:  # noqa: D401 - argparse API
        self.exit(2, f"{self.prog}: error: {message}\n")


def _top_level_help() -> str:
    width = max(len(name) for name in COMMANDS)
    lines = [
        "usage: gearmon <command> [options]",
        "",
        "Streaming gearbox condition monitoring: tooth-crack detection from vibration.",
        "",
        "commands:",
    ]
    lines += [f"  {name:<{width}}  {summary}" for name, (_, summary) in COMMANDS.items()]
    lines += ["", "Run `gearmon <command> --help` for the options of one command.", "",
              "exit codes (every command):",
              "  0    done",
              "  1    failed while running: an output that cannot be written (full disk, /dev/full), a node that stopped",
              "  2    a bad argument, setting, config file or input file: one line on stderr names it",
              "  130  stopped by Ctrl-C or SIGTERM",
              "  141  stdout's reader went away (`gearmon params | head -1`)"]
    return "\n".join(lines) + "\n"


def build_parser(name: str) -> tuple[argparse.ArgumentParser, object]:
    module_name, summary = COMMANDS[name]
    module = importlib.import_module(module_name)
    parser = CliParser(
        prog=f"gearmon {name}",
        description=(module.__doc__ or summary).strip(),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    module.configure(parser)
    return parser, module


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help", "help"):
        try:
            sys.stdout.write(_top_level_help())
            sys.stdout.flush()
        except BrokenPipeError:
            return _reader_gone()
        return 0
    if argv[0] in ("-V", "--version"):
        from services import gearmon_version

        print(f"gearmon {gearmon_version()}")
        return 0
    name = argv[0]
    if name not in COMMANDS:
        sys.stderr.write(f"gearmon: error: unknown command {name!r} (see `gearmon --help`)\n")
        return 2
    parser, module = build_parser(name)
    args = parser.parse_args(argv[1:])
    from services.logs import for_command_line

    for_command_line(f"gearmon {name}")  # a node's settings then stamp and filter its stderr (services/logs.py)
    try:
        code = int(module.run(args) or 0)
        sys.stdout.flush()  # here, so that a reader gone away is seen here (below), not at exit
        return code
    except UsageError as exc:
        sys.stderr.write(f"gearmon {name}: error: {exc}\n")
        return 2
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        return _reader_gone()


def _reader_gone() -> int:
    """stdout's reader went away (`gearmon params | head -1`): stop quietly, as a program killed
    by SIGPIPE would, with its exit code 141. What is still buffered for stdout goes nowhere
    (else Python reports the broken pipe once more when it flushes at exit)."""
    import os

    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, sys.stdout.fileno())
    os.close(devnull)
    return 141


if __name__ == "__main__":
    raise SystemExit(main())

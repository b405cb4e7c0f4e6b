"""The ``splitinfer`` command: a thin layer of subcommands over the library.

Each subcommand lives in its own module with ``add_arguments(parser)`` and ``run(args) -> int``;
only the module of the command being run is imported (``splitinfer --help`` and ``--version``
import none, so they answer without loading torch). Every option's help shows its default.
Results go to stdout, progress to stderr; bad input is one line on stderr and exit status 2.
"""
from __future__ import annotations

import argparse
import importlib
import sys

from splitinfer.core.errors import UserError

#: subcommand -> (module, one-line help)
COMMANDS = {
    "profile": ("splitinfer.cli.profile_cmd", "per-layer costs of a net (c_j, m_j, K_j, shapes)"),
    "scenario": ("splitinfer.cli.scenario_cmd", "show the resolved scenario and what it implies"),
    "launch": ("splitinfer.cli.launch_cmd", "start a swarm of emulated UAV workers and run a scenario"),
    "worker": ("splitinfer.cli.worker_cmd", "run one emulated UAV that joins a swarm over Zenoh"),
    "credential": ("splitinfer.cli.credential_cmd", "print one UAV's own credential, for a worker on another host"),
    "hub": ("splitinfer.cli.hub_cmd", "run the swarm's Zenoh router, for UAVs that reach only the hub (a star)"),
    "plan": ("splitinfer.cli.plan_cmd", "evaluate planners on the cost model over seeded scenarios"),
    "train": ("splitinfer.cli.train_cmd", "train a PPO/A2C planner and save a run folder"),
    "bench": ("splitinfer.cli.bench_cmd", "planners head to head on the real runtime; --suite paper"),
    "calibrate": ("splitinfer.cli.calibrate_cmd", "measure this host's compute and transport as a device kind"),
}


class DefaultsFormatter(argparse.HelpFormatter):
    """Appends ``(default: X)`` to an option's help unless the default is None, False or empty,
    or the help already says what happens by default."""

    def _get_help_string(self, action):
        text = action.help or ""
        d = action.default
        if ("default" in text or d is None or d is False or d == [] or d is argparse.SUPPRESS
                or not action.option_strings or action.nargs == 0):  # a switch: its help says what it does
            return text
        return f"{text} (default: %(default)s)"


class OneLineParser(argparse.ArgumentParser):
    """argparse, but a usage error is one line on stderr (no usage block), exit status 2."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("formatter_class", DefaultsFormatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str):  # noqa: D102 - argparse hook
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser(commands: dict | None = None, load: set[str] | None = None) -> argparse.ArgumentParser:
    """The parser with every subcommand; only those in ``load`` (default: all) get their options,
    which imports their modules."""
    parser = OneLineParser(prog="splitinfer", description="Split inference of real CNNs across a swarm of "
                           "emulated UAVs. 'splitinfer COMMAND --help' lists a command's options and defaults.")
    from splitinfer import __version__

    parser.add_argument("--version", action="version", version=f"splitinfer {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=OneLineParser)
    for name, (module_name, help_text) in (commands or COMMANDS).items():
        if load is not None and name not in load:
            sub.add_parser(name, help=help_text, description=help_text)
            continue
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name != module_name:
                raise
            continue  # a subcommand not built yet
        p = sub.add_parser(name, help=help_text, description=help_text)
        module.add_arguments(p)
        p.set_defaults(_run=module.run)
    return parser


def _command_in(argv: list[str]) -> set[str]:
    """The subcommand named on the command line (the first word that is not an option)."""
    for word in argv:
        if not word.startswith("-"):
            return {word}
    return set()


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    parser = build_parser(load=_command_in(argv))
    args = parser.parse_args(argv)
    if not getattr(args, "_run", None):
        parser.print_help(sys.stderr)
        return 2
    try:
        return int(args._run(args) or 0)
    except UserError as exc:
        print(f"splitinfer {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"splitinfer {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 1


if __name__ == "__main__":
    sys.exit(main())

"""``ocon``: inverse design of Bennett 4R linkages from sparse waypoints.

Each package owns its sub-commands (``register(subparsers)`` in its ``cli`` module). Only the module of the
command being run is imported: ``ocon --help`` and ``ocon BOGUS`` import no package, ``ocon train --help``
only ``ocon_net``'s command module, and heavy imports (torch, scipy, matplotlib) happen in the handlers.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import os
import sys
from collections.abc import Iterable

from .args import CLIError

# (command, the module whose register(subparsers) adds it, its line in `ocon --help`), in data-flow order;
# a module's commands are listed together. tests/test_cli_help.py checks the lines against the modules'.
COMMANDS = (
    ("data", "ocon_env.cli", "generate, inspect and plot datasets (Algorithms 1-2; Bennett, or --mechanism NAME)"),
    ("train", "ocon_net.cli", "train O-ConNet, an ablation or a baseline (supervised, paper Sec. V-A)"),
    (
        "evaluate",
        "ocon_net.cli",
        "metrics of a checkpoint on val/test, with the reference rows and the paper's numbers",
    ),
    ("table", "ocon_net.cli", "Table I: short multi-seed runs of the full model, the ablations and the baselines"),
    ("synthesize", "agents.cli", "find Bennett linkage parameters that pass given waypoints (any method)"),
    (
        "synthesize-path",
        "agents.cli",
        "find a Bennett linkage whose coupler point passes through your points (your frame, your units)",
    ),
    (
        "synthesize-motion",
        "agents.motion_cli",
        "find a linkage one of whose links carries a body through your poses (your frame, your units)",
    ),
    (
        "bench",
        "benchmarks.cli",
        "benchmark every synthesis method on the same held-out problems (table, CSV/JSON, figures)",
    ),
    ("show", "ocon_viz.cli", "view a design file: interactive HTML (default), PNG, GIF or MP4"),
    ("export", "ocon_viz.cli", "export a design file as a MuJoCo model (MJCF) of the closed loop"),
)


def _installed(module: str) -> bool:
    """Whether the package of ``module`` is there (looked up, not imported)."""
    return importlib.util.find_spec(module.split(".")[0]) is not None


def build_parser(commands: Iterable[str] | None = None) -> argparse.ArgumentParser:
    """The ``ocon`` parser. The command modules of ``commands`` (default: every module) add their
    sub-commands in full; each other command is a stub that carries only its line of ``ocon --help``."""
    parser = argparse.ArgumentParser(
        prog="ocon",
        description="Inverse design of Bennett 4R linkages: exact kinematics, the O-ConNet dataset and "
        "model, search and amortized synthesis, and the benchmark that compares them.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Run `ocon COMMAND --help` for a command's options.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    wanted = {module for name, module, _ in COMMANDS if commands is None or name in commands}
    registered: set[str] = set()
    for name, module, help_text in COMMANDS:
        if not _installed(module):
            continue  # that package is not part of this install: it has no commands
        if module not in wanted:
            sub.add_parser(name, help=help_text)
        elif module not in registered:
            registered.add(module)
            importlib.import_module(module).register(sub)
    return parser


def _command(argv: list[str]) -> str | None:
    """The command named on the command line: ``ocon`` itself has no option but --help before it."""
    return next((arg for arg in argv if not arg.startswith("-")), None)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    command = _command(argv)
    parser = build_parser(() if command is None else (command,))
    ns = parser.parse_args(argv)
    if not getattr(ns, "handler", None):
        parser.print_help()
        return 0 if ns.command is None else 2
    try:
        code = int(ns.handler(ns) or 0)
        sys.stdout.flush()  # a closed pipe shows up here, not in the interpreter's exit
        return code
    except (CLIError, ValueError, FileNotFoundError, PermissionError, IsADirectoryError, NotADirectoryError) as exc:
        message = " ".join(str(exc).split()) or type(exc).__name__  # one line, whatever the library wrote
        print(f"ocon {ns.command}: error: {message}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"ocon {ns.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader went away (`ocon ... | head`): stop quietly, as a pipeline expects
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())  # the interpreter's last flush would raise again
        return 141  # 128 + SIGPIPE, what a shell reports for a writer killed by a closed pipe


if __name__ == "__main__":
    sys.exit(main())

"""``ocon``: inverse design of Bennett 4R linkages from sparse waypoints.

Each package owns its sub-commands (``register(subparsers)`` in its ``cli`` module); heavy imports
happen inside the handlers, so ``ocon --help`` is instant.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from .args import CLIError

# (module, description) of every package's sub-command module, in data-flow order
_COMMAND_MODULES = ("ocon_env.cli", "ocon_net.cli", "agents.cli", "benchmarks.cli", "ocon_viz.cli")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="ocon",
        description="Inverse design of Bennett 4R linkages: exact kinematics, the O-ConNet dataset and "
        "model, search and amortized synthesis, and the benchmark that compares them.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Run `ocon COMMAND --help` for a command's options.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in _COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name and exc.name.split(".")[0] == name.split(".")[0]:
                continue  # that package has no commands yet
            raise
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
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

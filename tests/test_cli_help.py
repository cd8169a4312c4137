"""``ocon --help``, every command's --help and usage errors import no heavy package (no timing here).

Each case runs ``ocon_cli.main.main`` in a fresh interpreter and reads back ``sys.modules``: help and argument
errors must not import torch, scipy, matplotlib or gymnasium; ``ocon --help`` and an unknown command import none
of the project's packages (nor numpy), since only the command being run has its module imported. The package
inits are lazy for this (``ocon_env`` registers its environments once gymnasium is imported, in either order).
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from ocon_cli.main import COMMANDS, build_parser

MARK = "MODULES-AFTER-MAIN "
WRAPPER = f"""
import json, sys
from ocon_cli.main import main
try:
    code = main(sys.argv[1:])
except SystemExit as exc:
    code = exc.code
print({MARK!r} + json.dumps({{"code": code, "modules": sorted(sys.modules)}}), file=sys.stderr)
"""
HEAVY = ("torch", "scipy", "matplotlib", "gymnasium")
# commands whose registration reads no config dataclass from a numpy module: they import no numpy either
NUMPY_FREE = ("synthesize", "synthesize-path", "synthesize-motion", "show", "export")
PROJECT = ("ocon_env", "ocon_net", "agents", "benchmarks", "ocon_viz")


def run_main(*args: str) -> tuple[int, set[str], str]:
    """(exit code, top-level names of the imported modules, stderr) of ``ocon ARGS`` in a fresh interpreter."""
    proc = subprocess.run([sys.executable, "-c", WRAPPER, *args], capture_output=True, text=True, timeout=120)
    lines = [line for line in proc.stderr.splitlines() if line.startswith(MARK)]
    assert lines, f"ocon {' '.join(args)} did not return from main:\n{proc.stderr}"
    record = json.loads(lines[-1][len(MARK) :])
    return record["code"], {m.split(".")[0] for m in record["modules"]}, proc.stderr


@pytest.mark.parametrize("args", [(), ("--help",), ("bogus",), ("--bogus",)], ids=" ".join)
def test_top_level_help_and_errors_import_no_package(args):
    code, modules, stderr = run_main(*args)
    assert code == (0 if args in ((), ("--help",)) else 2), stderr
    assert not modules & {*PROJECT, "numpy", *HEAVY}, sorted(modules & {*PROJECT, "numpy", *HEAVY})


SUBCOMMAND_CASES = [(name, "--help") for name, _, _ in COMMANDS] + [
    ("data", "generate", "--help"),
    ("data", "info", "--help"),
    ("data", "plot", "--help"),
    ("data",),  # no action: prints the data help, exit 2
    ("train", "--epochs", "many"),  # usage errors
    ("bench", "--bogus"),
    ("synthesize", "--x0", "1"),
    ("show",),
]


@pytest.mark.parametrize("args", SUBCOMMAND_CASES, ids=" ".join)
def test_command_help_and_usage_errors_import_no_heavy_package(args):
    code, modules, stderr = run_main(*args)
    assert code == (0 if args[-1] == "--help" else 2), stderr
    assert not modules & set(HEAVY), f"ocon {' '.join(args)} imported {sorted(modules & set(HEAVY))}"


def test_command_table_matches_the_command_modules():
    """The one-line helps ``ocon --help`` shows without importing a module are the ones that module registers."""
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")  # the sub-parsers action
    registered = {choice.dest: choice.help for choice in sub._choices_actions}
    assert list(registered) == [name for name, _, _ in COMMANDS]
    assert registered == {name: help_text for name, _, help_text in COMMANDS}
    for name, module, _ in COMMANDS:
        assert sub.choices[name].get_default("handler").__module__ == module, name


@pytest.mark.parametrize("name", NUMPY_FREE)
def test_command_help_imports_no_numpy(name):
    code, modules, stderr = run_main(name, "--help")
    assert code == 0, stderr
    assert "numpy" not in modules, f"ocon {name} --help imported numpy"


def run_python(code: str) -> str:
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout.strip()


def test_package_imports_are_lazy_and_complete():
    """``import ocon_env, agents`` loads neither numpy nor gymnasium; the names appear on first use."""
    out = run_python(
        "import sys, ocon_env, agents; print(sorted({'numpy', 'gymnasium'} & set(sys.modules)));"
        "from agents import synthesize, OConNetPolicy; print(synthesize.__module__, agents.registry.__name__,"
        " ocon_env.scoring.__name__, sorted(set(agents.__all__) - set(dir(agents))))"
    )
    assert out.splitlines() == ["[]", "agents.registry agents.registry ocon_env.scoring []"]


@pytest.mark.parametrize(
    "code",
    [
        "import ocon_env; import gymnasium as gym",  # the package first: registered when gymnasium arrives
        "import gymnasium as gym; import ocon_env",  # gymnasium first: registered at the package's import
        "from gymnasium.envs.registration import registry; import ocon_env; import gymnasium as gym",
        "import gymnasium as gym; gym.make('ocon_env:Bennett-v0')",  # the id with its module, for tools
    ],
)
def test_environments_register_in_either_import_order(code):
    out = run_python(
        code + "; from ocon_env import _ENVS; from gymnasium.envs.registration import registry;"
        "print(gym.make('Bennett-v0').spec.id, gym.make('BennettPath-v0').spec.id,"
        " [env_id for env_id, _, _ in _ENVS if env_id not in registry])"
    )
    assert out == "Bennett-v0 BennettPath-v0 []"  # every id of the package's table is registered

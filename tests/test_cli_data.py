"""`ocon data ...` and the CLI's error contract: one line, non-zero exit, no traceback."""

import subprocess
import sys

import pytest

from ocon_cli.main import main


def run(*args):
    return subprocess.run([sys.executable, "-m", "ocon_cli", *args], capture_output=True, text=True, timeout=300)


def test_help_lists_commands():
    out = run("--help")
    assert out.returncode == 0
    assert "data" in out.stdout
    out = run("data", "generate", "--help")
    assert out.returncode == 0
    assert "--grid-size" in out.stdout
    assert "Candidates per axis" in out.stdout


def test_generate_info_plot(tmp_path, capsys):
    path = tmp_path / "d.npz"
    assert main(["data", "generate", "--grid-size", "31", "--out", str(path)]) == 0
    assert path.is_file()
    assert main(["data", "info", str(path)]) == 0
    text = capsys.readouterr().out
    assert "c99" in text
    assert "gate1_rejected_no_real_alpha23" in text
    png = tmp_path / "fig2.png"
    assert main(["data", "plot", str(path), "--out", str(png), "--n", "2"]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize(
    "args, needle",
    [
        (["data", "info", "/nonexistent/file.npz"], "no dataset file"),
        (["data", "generate", "--out", "x.txt"], ".npz"),
        (["data", "generate", "--grid-size", "21", "--out", "/proc/forbidden/d.npz"], "cannot write"),
        (["data", "generate", "--solver", "newton", "--out", "d.npz"], "solver"),
    ],
)
def test_user_errors_are_one_line(args, needle, tmp_path):
    out = subprocess.run(
        [sys.executable, "-m", "ocon_cli", *args], capture_output=True, text=True, cwd=tmp_path, timeout=300
    )
    assert out.returncode == 2
    assert needle in out.stderr
    assert "Traceback" not in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1


def test_wrong_file_type(tmp_path):
    bad = tmp_path / "bad.npz"
    bad.write_text("not a zip")
    out = run("data", "info", str(bad))
    assert out.returncode == 2
    assert "not a readable dataset" in out.stderr
    assert "Traceback" not in out.stderr


def test_a_closed_pipe_ends_the_command_quietly():
    """`ocon ... | head`: the reader closes the pipe before the command writes; the command exits with 141
    (128 + SIGPIPE, as a shell reports it) and no traceback."""
    p = subprocess.Popen([sys.executable, "-m", "ocon_cli", "synthesize-path", "--list"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE)  # fmt: skip
    p.stdout.close()  # nobody reads: the first write meets a closed pipe
    err = p.stderr.read().decode()
    assert p.wait(timeout=120) == 141, err
    assert "Traceback" not in err

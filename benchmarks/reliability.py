"""Reliability report: inputs tried, faults injected and survived, bytes lost (must be 0).

    python -m benchmarks.reliability [--kills 8] [--corruptions 40] [--skip-fuzz] [--skip-train]

Sections:
1. fuzzing (runs ``tests/test_fuzz.py`` and reads its counters): env actions and options, synthesize() inputs;
2. SIGKILL while a dataset file is being rewritten: the previous file must stay valid, byte for byte;
3. truncated and bit-flipped dataset files: each must be refused by ``load`` with a clear message;
4. CLI misuse (missing files, wrong types, other versions, unwritable folders): one line, exit 2, no traceback;
5. training killed with SIGKILL mid-run, then ``--resume``: same final metrics as an uninterrupted run.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def fuzz_section() -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        report = Path(tmp) / "fuzz.json"
        env = dict(os.environ, OCON_FUZZ_REPORT=str(report))
        proc = subprocess.run(
            [sys.executable, "-m", "pytest", "-q", str(ROOT / "tests" / "test_fuzz.py")],
            capture_output=True,
            text=True,
            env=env,
            cwd=ROOT,
        )
        counts = json.loads(report.read_text()) if report.exists() else {}
    counts["fuzz_tests_passed"] = proc.returncode == 0
    counts["fuzz_summary"] = proc.stdout.strip().splitlines()[-1] if proc.stdout.strip() else proc.stderr[-300:]
    return counts


_WRITER = """
import sys
from ocon_env import dataset as D
ds = D.generate(grid_size=int(sys.argv[2]), seed=int(sys.argv[3]))
print("ready", flush=True)
while True:
    ds.save(sys.argv[1])
"""


def dataset_kill_section(kills: int, rng: np.random.Generator) -> dict:
    from ocon_env import dataset

    survived = lost = 0
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "d.npz"
        original = dataset.generate(grid_size=121)
        original.save(path)
        before = path.read_bytes()
        for _ in range(kills):
            # the writer rewrites the same file with *the same* content over and over: whatever
            # instant it dies at, the file must be either the old bytes or the new (identical) ones
            proc = subprocess.Popen(
                [sys.executable, "-c", _WRITER, str(path), "121", "0"], stdout=subprocess.PIPE, text=True, cwd=ROOT
            )
            proc.stdout.readline()
            time.sleep(float(rng.uniform(0.05, 0.6)))
            proc.send_signal(signal.SIGKILL)
            proc.wait()
            try:
                ok = dataset.load(path).content_hash == original.content_hash and path.read_bytes() == before
            except ValueError:
                ok = False
            survived += ok
            lost += 0 if ok else len(before)
            for stray in Path(tmp).glob(".*.tmp"):
                stray.unlink()  # a killed writer leaves its temporary file; never the target
    return {"dataset_kills_injected": kills, "dataset_kills_survived": survived, "dataset_bytes_lost": lost}


def corruption_section(n: int, rng: np.random.Generator) -> dict:
    from ocon_env import dataset

    detected = 0
    with tempfile.TemporaryDirectory() as tmp:
        good = dataset.generate(grid_size=41).save(Path(tmp) / "good.npz")
        data = good.read_bytes()
        for i in range(n):
            bad = bytearray(data)
            if i % 2 == 0:
                bad = bad[: int(rng.integers(1, len(bad) - 1))]
            else:
                pos = int(rng.integers(0, len(bad)))
                bad[pos] ^= 1 << int(rng.integers(0, 8))
            path = Path(tmp) / f"bad{i}.npz"
            path.write_bytes(bytes(bad))
            try:
                dataset.load(path)
            except ValueError:
                detected += 1
    return {"dataset_corruptions_injected": n, "dataset_corruptions_detected": detected}


def cli_section() -> dict:
    cases = [
        ["data", "info", "/nonexistent.npz"],
        ["data", "info", str(ROOT / "README.md")],
        ["data", "generate", "--out", "/proc/nope/x.npz", "--grid-size", "11"],
        ["data", "generate", "--out", "x.csv"],
        ["evaluate", "--checkpoint", "/nonexistent.pt"],
        ["evaluate", "--checkpoint", str(ROOT / "README.md")],
        ["synthesize", "--method", "no-such-method", "--a12", "0.7", "--alpha12", "1.0"],
        ["synthesize", "--method", "analytic", "--waypoints", "/nonexistent.npy"],
        ["bench", "--quick", "--out", "/proc/nope"],
    ]
    clean = 0
    failures = []
    for args in cases:
        proc = subprocess.run(
            [sys.executable, "-m", "ocon_cli", *args],
            capture_output=True,
            text=True,
            cwd=tempfile.gettempdir(),
            timeout=600,
        )
        lines = proc.stderr.strip().splitlines()
        ok = proc.returncode != 0 and "Traceback" not in proc.stderr and len(lines) == 1
        clean += ok
        if not ok:
            failures.append(" ".join(args) + f" -> rc={proc.returncode}: {proc.stderr.strip()[-200:]}")
    return {"cli_misuse_tried": len(cases), "cli_misuse_clean_errors": clean, "cli_failures": failures}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--kills", type=int, default=8, help="SIGKILLs while writing a dataset (default: 8)")
    ap.add_argument("--corruptions", type=int, default=40, help="truncated / bit-flipped files (default: 40)")
    ap.add_argument("--skip-fuzz", action="store_true", help="skip the fuzz tests")
    ap.add_argument("--skip-train", action="store_true", help="skip the training kill/resume run")
    ap.add_argument("--json", help="also write the figures to this JSON file")
    ns = ap.parse_args(argv)
    rng = np.random.default_rng(0)
    fig: dict = {}
    if not ns.skip_fuzz:
        fig.update(fuzz_section())
    fig.update(dataset_kill_section(ns.kills, rng))
    fig.update(corruption_section(ns.corruptions, rng))
    fig.update(cli_section())
    if not ns.skip_train:
        try:
            from ocon_net.faults import kill_resume_check
        except ImportError as exc:
            fig["train_kill_resume"] = f"not run: {exc}"
        else:
            fig.update(kill_resume_check())
    for key, value in fig.items():
        if key == "cli_failures":
            for line in value:
                print(f"  CLI not clean: {line}")
            continue
        print(f"{key:<44} {value}")
    lost = fig.get("dataset_bytes_lost", 0) + fig.get("train_bytes_lost", 0)
    print(f"{'bytes lost (must be 0)':<44} {lost}")
    if ns.json:
        Path(ns.json).write_text(json.dumps(fig, indent=1))
    return 0 if lost == 0 else 1


if __name__ == "__main__":
    raise SystemExit(main())

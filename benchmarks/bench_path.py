"""Path-synthesis throughput and per-call cost, measured in one run (best of ``repeats`` after a burn-in; the machine is shared).

    python -m benchmarks.bench_path [--batch 4096] [--n-steps 3000] [--repeats 3] [--clock cpu|wall]
                                    [--against REV] [--no-small] [--no-env]
    python -m benchmarks.bench_path --jit [--calls 20] [--repeats 3]

Prints: design evaluations/s of :func:`ocon_env.path.fit` batched at N = 8 (64 samples + 2 Newton
steps, then Newton only on unconverged phases; issue 10 target >= 200,000/s), the Jacobian's cost as a
ratio to a fit (target <= 3x; both ``fit(jacobian=True)`` / ``fit()`` and the Jacobian alone at given
phases), the ordered and timed modes, one design at a time (:func:`ocon_env.path.fit_one`, the
environment's scorer, against :func:`ocon_env.path.fit`), one-shot ``BennettPath-v0`` steps/s through
``gym.make`` for N = 6 (target >= 5,000/s; a one-shot step costs a reset too, both timed), and the
small-batch table: ms per ``fit`` call for 1, 8 and 64 designs at N = 6 and 8, every timing, with and
without the Jacobian (what a least-squares solver pays per evaluation: per-call overhead, not throughput).

``--against REV`` also loads ``ocon_env/path.py`` as of git revision REV (``git show``; its imports
resolve to the current package) and times it on the same inputs, each measurement alternating between
the two, then prints old, new and old / new. The environment rate is the current module's only.
``--clock cpu`` (default) times with the process's CPU clock, which a busy machine's preemption does not
inflate (the scorer is single-threaded at these sizes); ``wall`` uses ``time.perf_counter``.

``--jit`` (issue 23) times the compiled kernels (:mod:`ocon_env.jit`) against the numpy reference in the
same run, N = 6 and 8, wall clock (the kernels run on every core numba is given): one design's
evaluation with its Jacobian (``ocon_env.path.fit`` against ``ocon_env.jit.api.fit``), per design in a
batch of 4096, one LM solve (``lm_batch`` on 32 problems x 8 starts at 5 % of each range, 300
evaluations at most: ms per (problem, start) row, and the solved count of each), and
``synthesize_path(method="oconnet+atlas+lm")`` per call (median over ``--calls`` held-out problems of
ocon_env/data's prior-study sets; ``--atlas-size``, default the quick run's 100,000 entries) and batched
(ms per problem), each with its solved count; the
targets: <= 20 ms per call, <= 2 ms per problem batched. The first compiled call of a fresh process
(numba's cache warm or cold) is printed as well.
"""

from __future__ import annotations

import argparse
import importlib.util
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

_CLOCKS = {"cpu": time.process_time, "wall": time.perf_counter}
SMALL_BATCHES = (1, 8, 64)
SMALL_N = (6, 8)


def load_revision(rev: str):
    """``ocon_env/path.py`` as of git revision ``rev``, as a module of the ``ocon_env`` package."""
    root = Path(__file__).resolve().parents[1]
    src = subprocess.run(
        ["git", "show", f"{rev}:ocon_env/path.py"], cwd=root, capture_output=True, text=True, check=True
    ).stdout
    name = "ocon_env._path_at_" + re.sub(r"\W", "_", rev)
    spec = importlib.util.spec_from_loader(name, loader=None)
    mod = importlib.util.module_from_spec(spec)
    mod.__package__ = "ocon_env"
    sys.modules[name] = mod  # dataclasses look their module up
    exec(compile(src, f"{rev}:ocon_env/path.py", "exec"), mod.__dict__)
    return mod


def _best(fns, repeats: int, clock, number: int = 1) -> list[float]:
    """Best time per call of each of ``fns`` over ``repeats`` runs of ``number`` calls, the functions
    alternating run by run (so a change in the machine's load hits all alike), after one burn-in each."""
    for fn in fns:
        fn()
    best = [np.inf] * len(fns)
    for _ in range(repeats):
        for i, fn in enumerate(fns):
            t0 = clock()
            for _ in range(number):
                fn()
            best[i] = min(best[i], (clock() - t0) / number)
    return best


def _proposals(n_problems: int, n_waypoints: int, seed: int, rng):
    """Near-miss proposals (the truth plus 2 % noise, a12 kept: residuals are not zero; a few fail Gate 1),
    waypoints, the timed offsets and the truth."""
    from ocon_env import path_data as PD

    probs = PD.generate(n_problems=n_problems, n_waypoints=n_waypoints, seed=seed)
    x = probs.x + rng.normal(0, 0.02, probs.x.shape)
    x[:, 0] = probs.x[:, 0]
    return x, probs.waypoints, probs.theta - probs.theta[:, :1], probs.x


def _jacobian_alone(P, x, theta):
    """A callable timing the Jacobian of module ``P`` at given phases (its private API, either vintage)."""
    if hasattr(P, "_split"):  # the (B, 1)-column internals before the flat rewrite
        a12, alpha12, s, q, rot, _ = P._split(x)
        shape = P._Shape(a12, alpha12, q)
        pts = P.base_positions(x, theta)
        return lambda: P._jacobian(shape, theta, s, rot, x[:, 6:9], pts, "world")
    shape = P._shape(x[:, 0], x[:, 1], x[:, 3:6])
    rep = np.repeat(np.arange(len(x)), theta.shape[1])
    pts = P._curve(theta.reshape(-1), P._Rows(P._SHAPE_ROWS[: P._N_CURVE], shape.rows[: P._N_CURVE, rep]))
    rot, jl = P._rotations(x[:, 6:9], True)
    sr = rot * np.exp(x[:, 2])[:, None, None]
    return lambda: P._jacobian(shape, theta.shape[1], pts, sr, jl)


def measure(
    batch: int = 4096, n_steps: int = 3000, repeats: int = 3, clock: str = "cpu", against=None, small=True, env=True
) -> dict:
    """The figures of the module docstring: {name: [value per module]}, modules [current] or [REV, current]."""
    from ocon_env import path as current

    mods = ([load_revision(against)] if against else []) + [current]
    tick = _CLOCKS[clock]
    rng = np.random.default_rng(0)
    out = {}
    x, w, delta, x_true = _proposals(batch, 8, 0, rng)
    t_fit = _best([lambda P=P: P.fit(x, w) for P in mods], repeats, tick)
    t_jac = _best([lambda P=P: P.fit(x, w, jacobian=True) for P in mods], repeats, tick)
    out["fit_per_s"] = [batch / t for t in t_fit]
    out["jacobian_ratio_with_fit"] = [a / b for a, b in zip(t_jac, t_fit, strict=True)]
    xf = np.where(current.feasibility(x)[0][:, None], x, x_true)  # the Jacobian's internals take feasible designs
    alone = [_jacobian_alone(P, xf, P.fit(xf, w).theta) for P in mods]
    out["jacobian_alone_ratio"] = [a / b for a, b in zip(_best(alone, repeats, tick), t_fit, strict=True)]
    sub = slice(0, batch // 4)
    t_ord = _best([lambda P=P: P.fit(x[sub], w[sub], "ordered") for P in mods], repeats, tick)
    out["ordered_per_s"] = [batch / 4 / t for t in t_ord]
    t_timed = _best([lambda P=P: P.fit(x, w, "timed", delta=delta) for P in mods], repeats, tick)
    out["timed_per_s"] = [batch / t for t in t_timed]

    x1, w1, _, _ = _proposals(256, 6, 1, rng)

    def singles(fn):
        return lambda: [fn(x1[i], w1[i]) for i in range(len(x1))]

    out["fit_one_us"] = [1e6 * t / len(x1) for t in _best([singles(P.fit_one) for P in mods], repeats, tick)]
    out["fit_single_us"] = [1e6 * t / len(x1) for t in _best([singles(P.fit) for P in mods], repeats, tick)]
    if env:
        import ocon_env  # noqa: F401  (registers BennettPath-v0)
        from benchmarks.env_speed import one_shot_episodes

        env_, run = one_shot_episodes(n_steps, "BennettPath-v0", n_waypoints=6)
        out["env_steps_per_s"] = [n_steps / _best([run], repeats, tick)[0]]
        env_.close()
    if small:
        for n in SMALL_N:
            xs, ws, ds, _ = _proposals(max(SMALL_BATCHES), n, 10 + n, rng)
            for timing in ("free", "ordered", "timed"):
                for b in SMALL_BATCHES:
                    xb, wb, db = (xs[0], ws[0], ds[0]) if b == 1 else (xs[:b], ws[:b], ds[:b])
                    kw = {"delta": db} if timing == "timed" else {}
                    for jac in (False, True):
                        fns = [
                            lambda P=P, xb=xb, wb=wb, timing=timing, jac=jac, kw=kw: P.fit(
                                xb, wb, timing, jacobian=jac, **kw
                            )
                            for P in mods
                        ]
                        best = _best(fns, max(repeats, 5), tick, number=max(2, 128 // b))
                        out[f"ms {timing} N={n} B={b} jac={int(jac)}"] = [1e3 * t for t in best]
    return out


def _jit_rows(calls: int, repeats: int, atlas_size: int) -> list[str]:
    """The lines of ``--jit`` (module docstring): compiled against numpy, measured in this run."""
    import os

    from agents import path_local as L
    from agents import synthesize_path
    from ocon_env import jit
    from ocon_env import path as P
    from ocon_env import path_data as PD

    if not jit.AVAILABLE:
        return ["--jit: numba is not installed (nothing compiled to time)"]
    from ocon_env.jit import api as J

    wall = time.perf_counter
    lines = []
    rng = np.random.default_rng(23)
    t0 = wall()
    probe = PD.generate(n_problems=2, n_waypoints=6, seed=1)
    J.fit(probe.x, probe.waypoints, jacobian=True)
    L.lm_batch(probe.waypoints, probe.x[:, None], max_nfev=3, compiled=True)
    lines.append(f"first compiled calls in this process (numba cache load or compile): {wall() - t0:.2f} s")
    saved = os.environ.get(jit.ENV)
    try:
        for n in SMALL_N:
            x, w, _, _ = _proposals(4096, n, 30 + n, rng)
            pair = [P.fit, J.fit]
            one = _best([lambda f=f, x=x, w=w: f(x[0], w[0], jacobian=True) for f in pair], max(repeats, 5), wall, 200)
            many = _best([lambda f=f, x=x, w=w: f(x, w, jacobian=True) for f in pair], repeats, wall)
            lines.append(f"N = {n}: one evaluation + Jacobian: numpy {1e6 * one[0]:.1f} us, compiled "
                         f"{1e6 * one[1]:.1f} us (x{one[0] / one[1]:.1f}); batched 4096: numpy "
                         f"{1e6 * many[0] / 4096:.2f} us/design, compiled {1e6 * many[1] / 4096:.2f} "
                         f"(x{many[0] / many[1]:.1f})")  # fmt: skip
            probs = PD.generate(n_problems=32, n_waypoints=n, seed=50 + n)
            x0 = probs.x[:, None] + rng.normal(0.0, 0.05, (32, 8, 12))
            x0[..., 0] = np.clip(x0[..., 0], 0.05, 0.95)
            out = {}
            for compiled in (False, True):
                best = np.inf
                for _ in range(repeats):
                    t = wall()
                    res = L.lm_batch(probs.waypoints, x0, max_nfev=300, compiled=compiled)
                    best = min(best, wall() - t)
                out[compiled] = (best, int(np.sum(res.best_fit <= 1e-9)), int(res.nfev.sum()))
            (tn, sn, en), (tc, sc, ec) = out[False], out[True]
            lines.append(f"  LM solve (lm_batch, 32 x 8 rows, <= 300 evaluations): numpy {1e3 * tn / 256:.2f} ms/row "
                         f"({1e6 * tn / en:.1f} us/evaluation, {sn}/32 solved), compiled {1e3 * tc / 256:.2f} ms/row "
                         f"({1e6 * tc / ec:.1f} us/evaluation, {sc}/32 solved): x{tn / tc:.1f}")  # fmt: skip
            ws = PD.shipped(PD.SHIPPED[f"prior-study-n{n}"]).waypoints[:calls]
            opts = {"method": "oconnet+atlas+lm", "size": atlas_size}
            synthesize_path(ws[0], **opts)  # the prior and the atlas loaded
            for mode, name in (("0", "numpy"), ("1", "compiled")):
                os.environ[jit.ENV] = mode
                times, solved = [], 0
                for w1 in ws:
                    t = wall()
                    r = synthesize_path(w1, **opts)
                    times.append(wall() - t)
                    solved += bool(r.success)
                t = wall()
                batch = synthesize_path(ws, **opts)
                tb = (wall() - t) / len(ws)
                ok_b = sum(bool(r.success) for r in batch)
                lines.append(f"  oconnet+atlas+lm, {name:8s}: {1e3 * np.median(times):7.1f} ms per call (median, "
                             f"{solved}/{len(ws)} solved), {1e3 * tb:7.1f} ms per problem batched ({ok_b}/{len(ws)} "
                             f"solved)  (targets 20 ms, 2 ms)")  # fmt: skip
    finally:
        if saved is None:
            os.environ.pop(jit.ENV, None)
        else:
            os.environ[jit.ENV] = saved
    return lines


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=4096)
    ap.add_argument("--n-steps", type=int, default=3000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--clock", choices=sorted(_CLOCKS), default="cpu", help="cpu: process time; wall: perf_counter")
    ap.add_argument("--against", metavar="REV", help="also time ocon_env/path.py as of this git revision")
    ap.add_argument("--no-small", action="store_true", help="skip the small-batch table")
    ap.add_argument("--no-env", action="store_true", help="skip the BennettPath-v0 rate")
    ap.add_argument("--jit", action="store_true", help="only the compiled kernels against numpy (issue 23)")
    ap.add_argument("--calls", type=int, default=20, help="--jit: held-out problems per synthesize_path figure")
    ap.add_argument("--atlas-size", type=int, default=100_000, help="--jit: the atlas (the quick run's 100k)")
    ns = ap.parse_args(argv)
    if ns.jit:
        import numba
        import torch

        torch.set_num_threads(1)  # as benchmarks.latency: the prior's forward pass, one problem a call
        print(f"(wall time; numba {numba.__version__}, {numba.get_num_threads()} threads; torch 1 thread)")
        for line in _jit_rows(ns.calls, ns.repeats, ns.atlas_size):
            print(line)
        return 0
    m = measure(ns.batch, ns.n_steps, ns.repeats, ns.clock, ns.against, not ns.no_small, not ns.no_env)

    def fig(key: str, fmt: str) -> str:
        vals = m[key]
        if len(vals) == 1:
            return format(vals[0], fmt)
        old, new = vals
        return f"{format(new, fmt)} (was {format(old, fmt)}, x{new / old:.2f})"

    clock = "CPU" if ns.clock == "cpu" else "wall"
    print(f"({clock} time{'; against ' + ns.against if ns.against else ''})")
    print(f"fit, world + free, N = 8, batch {ns.batch}: {fig('fit_per_s', ',.0f')} designs/s  (target >= 200,000)")
    print(
        f"  Jacobian: fit(jacobian=True) / fit() = {fig('jacobian_ratio_with_fit', '.2f')}, "
        f"Jacobian alone at given phases / fit() = {fig('jacobian_alone_ratio', '.2f')}  (target <= 3x)"
    )
    print(f"  ordered: {fig('ordered_per_s', ',.0f')} designs/s; timed: {fig('timed_per_s', ',.0f')} designs/s")
    print(f"  one design, N = 6: fit_one {fig('fit_one_us', '.0f')} us, fit {fig('fit_single_us', '.0f')} us")
    if "env_steps_per_s" in m:
        print(
            f"BennettPath-v0 one-shot, N = 6, via gym.make: {m['env_steps_per_s'][0]:,.0f} steps/s  (target >= 5,000)"
        )
    rows = [k for k in m if k.startswith("ms ")]
    if rows:
        head = "old ms   new ms  old/new" if ns.against else "ms"
        print(f"fit() per call, near-miss proposals (world frame):  {head}")
        for k in rows:
            vals = m[k]
            cells = f"{vals[0]:7.3f}  {vals[1]:7.3f}  {vals[0] / vals[1]:6.2f}" if len(vals) == 2 else f"{vals[0]:7.3f}"
            print(f"  {k[3:]:28s} {cells}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""FK speed: closed form (numpy, torch) against the paper's LM solve, and dataset build time.

Prints measured figures and ratios taken in one run (this machine is shared and noisy):

    python -m benchmarks.bench_fk [--lm-samples 4] [--repeats 3] [--json out.json]

Targets (DESIGN.md section 6): closed form >= 10,000 x LM per trajectory, >= 30 M joint positions/s,
the whole default dataset in <= 5 s; Goldberg 5R's tracked point (issue 20) within 3 x of Bennett's
positions per second, batched, both timed in turn in one run; Bricard 6R's continuation >= 100 x scipy's
closure solve per configuration. Also Gate 3's reading (clean rejection and injected-jump catch
rate), and, when the environment exists, env steps/s and scorer proposals/s.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from ocon_env import dataset, kinematics, mechanisms
from ocon_env.mechanisms.base import Mechanism

from .figure_table import report


def _best_time(fn, repeats: int) -> float:
    fn()  # burn-in
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def _feasible_grid():
    a12, alpha12 = dataset.candidate_grid()
    ok = kinematics.alpha23(a12, alpha12)[1]
    return a12[ok], alpha12[ok]


def measure_fk(lm_samples: int = 4, repeats: int = 3) -> dict:
    import torch

    from ocon_env import kinematics_torch as KT
    from ocon_env import lm_solver

    a12, alpha12 = _feasible_grid()
    n_pos = a12.size * 360
    t_np = _best_time(lambda: kinematics.trajectory(a12, alpha12), repeats)
    ta, tal = torch.from_numpy(a12), torch.from_numpy(alpha12)
    with torch.no_grad():
        t_torch = _best_time(lambda: KT.trajectory(ta, tal), repeats)
    rng = np.random.default_rng(0)
    pick = rng.choice(a12.size, lm_samples, replace=False)
    t0 = time.perf_counter()
    for i in pick:
        lm_solver.solve_trajectory(float(a12[i]), float(alpha12[i]))
    t_lm = (time.perf_counter() - t0) / lm_samples
    per_traj_cf = t_np / a12.size
    return {
        "mechanisms": int(a12.size),
        "closed_form_numpy_positions_per_s": n_pos / t_np,
        "closed_form_torch_cpu_positions_per_s": n_pos / t_torch,
        "lm_s_per_trajectory": t_lm,
        "lm_positions_per_s": 360 / t_lm,
        "closed_form_s_per_trajectory": per_traj_cf,
        "speedup_closed_form_vs_lm": t_lm / per_traj_cf,
        "speedup_torch_vs_lm": t_lm / (t_torch / a12.size),
    }


def _best_times(fns, repeats: int) -> list[float]:
    """Best time of each of ``fns``, timed in turn (a b a b ...) so a drift in the machine's speed hits both."""
    for fn in fns:
        fn()  # burn-in
    best = [np.inf] * len(fns)
    for _ in range(repeats):
        for k, fn in enumerate(fns):
            t0 = time.perf_counter()
            fn()
            best[k] = min(best[k], time.perf_counter() - t0)
    return best


def measure_goldberg_fk(repeats: int = 3, dh_shapes: int = 1000) -> dict:
    """Goldberg 5R's tracked point (the joint on axis 4) over one turn, 360 frames, for as many sampled
    shapes as Bennett's feasible grid, beside Bennett's joint 3 (``kinematics.trajectory``) timed in turn;
    and the generic path (``Mechanism.trace``: 4 x 4 D-H products of every frame) on ``dh_shapes`` shapes."""
    goldberg = mechanisms.get("goldberg5r")
    a12, alpha12 = _feasible_grid()
    xs = goldberg.sample(0, a12.size)[:, None, :]
    theta = kinematics.driving_angles(360)
    t_bennett, t_goldberg = _best_times(
        [lambda: kinematics.trajectory(a12, alpha12), lambda: goldberg.trace(xs, theta)], repeats
    )
    (t_dh,) = _best_times([lambda: Mechanism.trace(goldberg, xs[:dh_shapes], theta)], 1)
    n_pos = a12.size * theta.size
    return {
        "goldberg_mechanisms": int(a12.size),
        "goldberg_tracked_point_positions_per_s": n_pos / t_goldberg,
        "goldberg_bennett_positions_per_s_same_run": n_pos / t_bennett,
        "goldberg_slowdown_vs_bennett": t_goldberg / t_bennett,
        "goldberg_dh_product_positions_per_s": dh_shapes * theta.size / t_dh,
    }


def measure_dataset(repeats: int = 2, lm_t_per_traj: float | None = None, workers: int = 2) -> dict:
    t = _best_time(lambda: dataset.generate(), repeats)
    out = {"dataset_closed_form_s": t}
    if lm_t_per_traj is not None:
        n_kept = int(
            kinematics.alpha23(*dataset.candidate_grid())[1].sum()
        )  # Gate 1 survivors: the LM path solves these
        out["dataset_lm_extrapolated_s"] = lm_t_per_traj * n_kept / workers
        out["dataset_lm_workers"] = workers
    return out


def measure_gate3(n_jumps: int = 2000, seed: int = 0) -> dict:
    a12, alpha12 = _feasible_grid()
    clean = dataset.lowpass(kinematics.trajectory(a12, alpha12), 72)
    rejected = float(np.mean(dataset.jump_ratio(clean) > 3.0))
    rng = np.random.default_rng(seed)
    pick = rng.choice(a12.size, n_jumps, replace=False)
    traj = kinematics.trajectory(a12[pick], alpha12[pick])
    extent = np.linalg.norm(traj.max(1) - traj.min(1), axis=-1)
    sizes = rng.uniform(0.02, 0.3, n_jumps)
    for i in range(n_jumps):
        start, length = rng.integers(360), rng.integers(1, 120)
        d = rng.normal(size=3)
        traj[i, (start + np.arange(length)) % 360] += sizes[i] * extent[i] * d / np.linalg.norm(d)
    caught = dataset.jump_ratio(dataset.lowpass(traj, 72)) > 3.0
    literal = np.linalg.norm(np.diff(clean, axis=1), axis=-1)
    literal_rej = float(np.mean(literal.max(1) > 3 * literal.std(1)))
    meanstd_rej = float(np.mean(literal.max(1) > literal.mean(1) + 3 * literal.std(1)))
    return {
        "gate3_clean_rejected_fraction": rejected,
        "gate3_injected_caught_fraction": float(caught.mean()),
        "gate3_injected_caught_fraction_size_ge_5pct": float(caught[sizes >= 0.05].mean()),
        "gate3_literal_paper_reading_clean_rejected": literal_rej,
        "gate3_mean_plus_3std_clean_rejected": meanstd_rej,
    }


def measure_bricard_fk(shapes: int = 256, frames: int = 64, scipy_shapes: int = 4, repeats: int = 2) -> dict:
    """Bricard 6R (issue 21): joint angles of ``shapes`` sampled cranks at ``frames`` input angles by
    continuation (a fresh family instance each run, so the timing includes tracing every cycle, then the
    batched Newton polish), against scipy's least_squares closure solve per configuration
    (``lm_solver.solve_loop``: the five other joints, input held, warm-started frame to frame from our
    first frame's configuration, tol 1e-12) on ``scipy_shapes`` of the same shapes, in one run."""
    from ocon_env import lm_solver
    from ocon_env.mechanisms.bricard import Bricard
    from ocon_env.mechanisms.continuation import residual_max

    out = {}
    theta = kinematics.driving_angles(frames)
    for kind in ("line", "plane"):
        xs = mechanisms.get(f"bricard-{kind}").sample(0, shapes)
        box = {}

        def ours(kind=kind, xs=xs, box=box):
            box["q"] = Bricard(kind).joint_angles(xs[:, None, :], theta)

        def scipy_solve(kind=kind, xs=xs, box=box):
            m = mechanisms.get(f"bricard-{kind}")
            for x in xs[:scipy_shapes]:
                start = np.delete(m.joint_angles(x, theta[0]), m.input_joint)
                lm_solver.solve_loop(m, x, theta, tol=1e-12, start=start)

        t_ours, t_scipy = _best_times([ours, scipy_solve], repeats)
        dh = np.broadcast_to(mechanisms.get(f"bricard-{kind}").dh(xs)[:, None], (shapes, frames, 6, 3))
        per_ours, per_scipy = t_ours / (shapes * frames), t_scipy / (scipy_shapes * frames)
        out.update({
            f"bricard_{kind}_configs_per_s": 1.0 / per_ours,
            f"bricard_{kind}_scipy_configs_per_s": 1.0 / per_scipy,
            f"bricard_{kind}_speedup_vs_scipy": per_scipy / per_ours,
            f"bricard_{kind}_worst_loop_residual": float(residual_max(dh, box["q"]).max()),
        })  # fmt: skip
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--lm-samples", type=int, default=4, help="LM trajectories timed (default: 4)")
    ap.add_argument("--repeats", type=int, default=3, help="timed repeats after burn-in; best is kept (default: 3)")
    ap.add_argument("--json", help="also write the figures to this JSON file")
    ap.add_argument("--no-env", action="store_true", help="skip the environment / scorer figures")
    ns = ap.parse_args(argv)

    fig = measure_fk(ns.lm_samples, ns.repeats)
    fig.update(measure_goldberg_fk(ns.repeats))
    fig.update(measure_bricard_fk(repeats=ns.repeats))
    fig.update(measure_dataset(lm_t_per_traj=fig["lm_s_per_trajectory"]))
    fig.update(measure_gate3())
    if not ns.no_env:
        try:
            from benchmarks import env_speed
        except ImportError:
            env_speed = None
        if env_speed is not None:
            fig.update(env_speed.measure())

    rows = [
        ("closed form, numpy", f"{fig['closed_form_numpy_positions_per_s'] / 1e6:8.1f} M positions/s", ">= 30 M/s"),
        ("closed form, torch CPU", f"{fig['closed_form_torch_cpu_positions_per_s'] / 1e6:8.1f} M positions/s", ""),
        (
            "Goldberg 5R tracked point, closed form",
            f"{fig['goldberg_tracked_point_positions_per_s'] / 1e6:8.1f} M positions/s",
            "",
        ),
        (
            "  its time / Bennett joint 3's, timed in turn",
            f"{fig['goldberg_slowdown_vs_bennett']:5.2f} x (Bennett {fig['goldberg_bennett_positions_per_s_same_run'] / 1e6:.1f} M/s)",
            "<= 3 x",
        ),
        (
            "Goldberg 5R through D-H products (Mechanism.trace)",
            f"{fig['goldberg_dh_product_positions_per_s'] / 1e6:8.2f} M positions/s",
            "",
        ),
        *(
            row
            for kind in ("line", "plane")
            for row in (
                (
                    f"Bricard {kind}: continuation + polish",
                    f"{fig[f'bricard_{kind}_configs_per_s']:10,.0f} configs/s "
                    f"(worst loop residual {fig[f'bricard_{kind}_worst_loop_residual']:.1e})",
                    "<= 1e-12",
                ),
                (
                    "  scipy least_squares per configuration, same run",
                    f"{fig[f'bricard_{kind}_scipy_configs_per_s']:10,.0f} configs/s "
                    f"({fig[f'bricard_{kind}_speedup_vs_scipy']:.0f} x)",
                    ">= 100 x",
                ),
            )
        ),
        ("LM (paper), scipy", f"{fig['lm_s_per_trajectory']:8.3f} s / trajectory", "reference"),
        ("closed form vs LM, per trajectory", f"{fig['speedup_closed_form_vs_lm']:8.0f} x", ">= 10,000 x"),
        ("default dataset, closed form", f"{fig['dataset_closed_form_s']:8.2f} s", "<= 5 s"),
        ("default dataset, LM path (extrapolated, 2 workers)", f"{fig['dataset_lm_extrapolated_s'] / 3600:8.2f} h", ""),
        ("Gate 3: clean samples rejected", f"{100 * fig['gate3_clean_rejected_fraction']:8.2f} %", "< 1 %"),
        (
            "Gate 3: injected jumps caught (2-30 % of extent)",
            f"{100 * fig['gate3_injected_caught_fraction']:8.2f} %",
            "",
        ),
        (
            "Gate 3: injected jumps caught (>= 5 % of extent)",
            f"{100 * fig['gate3_injected_caught_fraction_size_ge_5pct']:8.2f} %",
            "",
        ),
        (
            "Gate 3 literal (max step > 3 std): clean rejected",
            f"{100 * fig['gate3_literal_paper_reading_clean_rejected']:8.2f} %",
            "paper's text",
        ),
        (
            "Gate 3 max step > mean + 3 std: clean rejected",
            f"{100 * fig['gate3_mean_plus_3std_clean_rejected']:8.2f} %",
            "",
        ),
    ]
    for key, label, target in (
        ("env_steps_per_s", "Bennett-v0 one-shot via gym.make", ">= 10,000 steps/s"),
        ("proposals_per_s", "batched scorer, known phase", ">= 1 M proposals/s"),
    ):
        if key in fig:
            rows.append((label, f"{fig[key]:12,.0f} /s", target))
    report(rows, fig, ns.json)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

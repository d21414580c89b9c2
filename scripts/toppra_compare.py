"""phasedp against TOPP-RA on TOPP-RA's own problems: durations, errors, wall times.

Random 6-DOF spline paths (seeded) with joint velocity and acceleration limits, built with
toppra and converted through toppra's canonical linear form (`phasedp.Problem.from_toppra`). For
each path: toppra's TOPPRA (Seidel LP, its default) at 100, 1000 and 10000 stages; phasedp's
grid-free `plan` on the rows at 1000 and 10000 stage points, and its grid DP (`solve`, 1025²) at
1000; and, as the converged reference,
phasedp's plan on 100000 stage points (the rows are linear in s between stage points, so the
reference is the smooth path's optimum to second order in the stage spacing). Prints a markdown
table; `--paths N --quick` for CI.

Usage: python scripts/toppra_compare.py [--paths 5] [--seed 1] [--quick] [--repeat 1]
       python scripts/toppra_compare.py --success 100 [--seed 7]   (plans found, their checks)
"""

import argparse
import os
import time

# One BLAS thread (unless the caller says otherwise), set before numpy loads it: after toppra's
# numpy calls OpenBLAS's idle workers spin for a while on the cores phasedp's threads then plan
# on (measured on 2 cores: phasedp at 1000 stages 0.017-0.020 s with one BLAS thread, 0.021-0.027 s
# with OpenBLAS's default; toppra's own times the same either way, BENCHMARKS.md).
for _name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS"):
    os.environ.setdefault(_name, "1")

import numpy as np  # noqa: E402
import toppra  # noqa: E402
import toppra.algorithm as algo  # noqa: E402
import toppra.constraint as constraint  # noqa: E402

import phasedp  # noqa: E402


def random_path(rng, dof=6, waypoints=6):
    ss = np.linspace(0, 1, waypoints)
    q = rng.uniform(-1.0, 1.0, size=(waypoints, dof))
    path = toppra.SplineInterpolator(ss, q)
    vlim = rng.uniform(0.5, 2.0, size=dof)
    alim = rng.uniform(1.0, 4.0, size=dof)
    return path, [
        constraint.JointVelocityConstraint(np.vstack([-vlim, vlim]).T),
        constraint.JointAccelerationConstraint(np.vstack([-alim, alim]).T),
    ]


# Each wall time is the least of this many runs (the machines these run on are shared).
REPEAT = 1


def toppra_duration(path, constraints, stages):
    grid = np.linspace(path.path_interval[0], path.path_interval[1], stages + 1)
    walls = []
    for _ in range(REPEAT):
        instance = algo.TOPPRA(constraints, path, gridpoints=grid, parametrizer="ParametrizeConstAccel")
        t = time.perf_counter()
        trajectory = instance.compute_trajectory(0, 0)
        walls.append(time.perf_counter() - t)
    return (trajectory.duration if trajectory is not None else float("nan")), min(walls)


def phasedp_duration(path, constraints, stages):
    problem = phasedp.Problem.from_toppra(path, constraints, stages + 1)
    walls = []
    for _ in range(REPEAT):
        t = time.perf_counter()
        plan = phasedp.plan(problem)
        walls.append(time.perf_counter() - t)
    return plan.duration_s, min(walls), plan.constraint_check


def phasedp_solve(path, constraints, stages):
    """The grid DP's V(start) on the same rows (march, CPU, the problem's 1025² grid: an upper
    bound of the optimum by construction) and its wall time."""
    problem = phasedp.Problem.from_toppra(path, constraints, stages + 1)
    walls = []
    for _ in range(REPEAT):
        t = time.perf_counter()
        solved = phasedp.solve(problem, backend="cpu")
        walls.append(time.perf_counter() - t)
    return solved.start_cost_s, min(walls)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--paths", type=int, default=5)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--quick", action="store_true", help="100 and 1000 stages only")
    parser.add_argument(
        "--success", type=int, metavar="N",
        help="plan N random paths at 1000 stages and count the plans found and their checks",
    )
    parser.add_argument(
        "--repeat", type=int, default=1, help="each wall time the least of this many runs"
    )
    args = parser.parse_args()
    global REPEAT
    REPEAT = max(1, args.repeat)
    rng = np.random.default_rng(args.seed)
    if args.success:
        success(rng, args.success)
        return
    stage_counts = [100, 1000] if args.quick else [100, 1000, 10000]
    reference_stages = 10000 if args.quick else 99999
    print("| path | reference T (s) | solver | stages | T (s) | error vs reference | wall (s) |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    worst = 0.0
    gaps = []
    for k in range(args.paths):
        path, constraints = random_path(rng)
        reference = phasedp.plan(
            phasedp.Problem.from_toppra(path, constraints, reference_stages + 1)
        ).duration_s
        rows = []
        for n in stage_counts:
            t, wall = toppra_duration(path, constraints, n)
            rows.append(("toppra (TOPPRA, Seidel)", n, t, wall))
        for n in stage_counts[1:]:
            t, wall, check = phasedp_duration(path, constraints, n)
            rows.append((f"phasedp plan (check {check:.0e})", n, t, wall))
            if n == stage_counts[-1]:
                worst = max(worst, abs(t / reference - 1))
            if n == 1000:
                v, wall = phasedp_solve(path, constraints, n)
                rows.append(("phasedp solve 1025² (DP)", n, v, wall))
                gaps.append(v / t - 1)
        for solver, n, t, wall in rows:
            print(
                f"| {k} | {reference:.9f} | {solver} | {n} | {t:.9f} | {t / reference - 1:+.2e} | {wall:.4f} |"
            )
    print(f"\nworst relative difference of phasedp at {stage_counts[-1]} stages: {worst:.2e}")
    print(
        "solve 1025² V(start) against the plan on the same 1000-stage rows: "
        + ", ".join(f"{g:+.3%}" for g in gaps)
    )
    if min(gaps) < -1e-9:
        raise SystemExit("the DP's V(start) is below the plan on the same rows: not an upper bound")
    if not worst < 1e-3:
        raise SystemExit("phasedp's plan is off the converged reference by more than 1e-3")


def success(rng, count):
    """Plans `count` random paths at 1000 stages: how many are found, their checks, and their
    durations against TOPP-RA's at the same stages."""
    checks, ratios = [], []
    for _ in range(count):
        path, constraints = random_path(rng)
        problem = phasedp.Problem.from_toppra(path, constraints, 1001)
        plan = phasedp.plan(problem)
        if plan.no_plan_reason is None and plan.duration_s is not None:
            checks.append(plan.constraint_check)
            ratios.append(plan.duration_s / toppra_duration(path, constraints, 1000)[0] - 1)
    checks = np.array(checks)
    print(f"plans found: {len(checks)} of {count}")
    print(f"check <= 1e-9: {int((checks <= 1e-9).sum())}, <= 1e-8: {int((checks <= 1e-8).sum())}, "
          f"largest {checks.max():.2e}, median {np.median(checks):.2e}")
    print(f"duration against TOPP-RA at 1000 stages: {min(ratios):+.2e} ... {max(ratios):+.2e}")
    if len(checks) < count:
        raise SystemExit("a plan was not found")


if __name__ == "__main__":
    main()

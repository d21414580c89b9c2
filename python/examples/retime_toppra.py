"""Retime a robot path with phasedp: a toppra path and its joint limits as a Problem of rows,
the grid-free time-optimal plan, and q(t), q̇(t), q̈(t) against the limits.

    pip install "./python[toppra]" matplotlib
    python python/examples/retime_toppra.py --out out/retime

Prints the duration and the largest joint velocity and acceleration over their limits; writes
retime.png (with matplotlib) and the plan's files to --out. The plan keeps the rows, which are
toppra's limits at the stage points, linear between them; on the smooth path itself the limits
hold to about the stage spacing (measured: |q̇|/limit 1.00006 and |q̈|/limit 1.000002 at 2001
stages, seed 3).
"""

import argparse
from pathlib import Path

import numpy as np
import toppra
import toppra.constraint as constraint

import phasedp


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=3)
    parser.add_argument("--stages", type=int, default=2001)
    parser.add_argument("--out", type=Path, default=Path("out/retime"))
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
    dof = 6
    path = toppra.SplineInterpolator(np.linspace(0, 1, 6), rng.uniform(-1, 1, size=(6, dof)))
    vlim = rng.uniform(0.5, 2.0, size=dof)
    alim = rng.uniform(1.0, 4.0, size=dof)
    constraints = [
        constraint.JointVelocityConstraint(np.vstack([-vlim, vlim]).T),
        constraint.JointAccelerationConstraint(np.vstack([-alim, alim]).T),
    ]
    problem = phasedp.Problem.from_toppra(path, constraints, args.stages)
    plan = phasedp.plan(problem)
    plan.save(args.out)
    t, s, sd, sdd = (plan.trajectory[k] for k in ("t", "s", "s_dot", "s_ddot"))
    q = path(s)
    qd = path(s, 1) * sd[:, None]
    qdd = path(s, 2) * (sd**2)[:, None] + path(s, 1) * sdd[:, None]
    v_ratio = np.max(np.abs(qd) / vlim)
    a_ratio = np.max(np.abs(qdd) / alim)
    print(
        f"T = {plan.duration_s:.6f} s, {len(plan.switch_points)} switch points; "
        f"largest |q̇|/limit {v_ratio:.6f}, |q̈|/limit {a_ratio:.6f}; "
        f"constraint check {plan.constraint_check:.1e}"
    )
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("matplotlib is not installed: no retime.png")
        return
    fig, axes = plt.subplots(3, 1, figsize=(10, 9), sharex=True)
    for j in range(dof):
        colour = f"C{j}"
        axes[0].plot(t, q[:, j], colour, label=f"joint {j + 1}")
        axes[1].plot(t, qd[:, j], colour)
        axes[1].axhline(vlim[j], color=colour, ls=":", lw=0.8)
        axes[1].axhline(-vlim[j], color=colour, ls=":", lw=0.8)
        axes[2].plot(t, qdd[:, j], colour)
        axes[2].axhline(alim[j], color=colour, ls=":", lw=0.8)
        axes[2].axhline(-alim[j], color=colour, ls=":", lw=0.8)
    axes[0].set_ylabel("q (rad)")
    axes[1].set_ylabel("dq/dt (rad/s)")
    axes[2].set_ylabel("d²q/dt² (rad/s²)")
    axes[2].set_xlabel("t (s)")
    axes[0].legend(ncol=6, fontsize=8)
    axes[0].set_title(
        f"phasedp's time-optimal retiming: T = {plan.duration_s:.4f} s (dotted: the joint limits)"
    )
    fig.tight_layout()
    fig.savefig(args.out / "retime.png", dpi=110)
    print(f"wrote {args.out / 'retime.png'}")


if __name__ == "__main__":
    main()

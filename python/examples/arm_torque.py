"""A torque-limited 2-link arm on a joint-space path, planned by phasedp and by TOPP-RA, and with
viscous joint friction, which TOPP-RA's `x = ṡ²` form cannot hold (a `d·ṡ` term in the rows).

    pip install "./python[toppra]"
    python python/examples/arm_torque.py

The arm: two links (lengths 0.5 and 0.4 m) with point masses (2 and 1 kg) at their ends, in a
vertical plane, torque limits ±30 and ±12 N·m; the path bends once between two joint
configurations. Along a path `q(s)` the joint velocity is `q' ṡ` and the acceleration
`q' s̈ + q'' ṡ²`, so the inverse dynamics `τ = M q̈ + C(q, q̇) q̇ + g(q) + D q̇` is linear in `s̈`,
`ṡ²` and `ṡ`: each joint's `|τ_i| ≤ τmax_i` is two rows `a·s̈ + b·ṡ² + d·ṡ + c ≤ 0`
(`rows`). Prints the durations, the wall times and each plan's constraint check.
"""

import time

import numpy as np

import phasedp

# Link lengths (m), end masses (kg), gravity (m/s², along −y).
L1, L2, M1, M2, G = 0.5, 0.4, 2.0, 1.0, 9.81
# Torque limits, N·m.
TAU_MAX = np.array([30.0, 12.0])


def inverse_dynamics(q, qd, qdd, viscous=(0.0, 0.0)):
    """τ = M(q) q̈ + C(q, q̇) q̇ + g(q) + D q̇ of the arm, N·m."""
    q1, q2 = q
    c2, s2 = np.cos(q2), np.sin(q2)
    m11 = (M1 + M2) * L1**2 + M2 * L2**2 + 2 * M2 * L1 * L2 * c2
    m12 = M2 * L2**2 + M2 * L1 * L2 * c2
    m22 = M2 * L2**2
    h = M2 * L1 * L2 * s2
    coriolis = np.array([-h * (2 * qd[0] * qd[1] + qd[1] ** 2), h * qd[0] ** 2])
    gravity = np.array(
        [
            (M1 + M2) * G * L1 * np.cos(q1) + M2 * G * L2 * np.cos(q1 + q2),
            M2 * G * L2 * np.cos(q1 + q2),
        ]
    )
    inertia = np.array([m11 * qdd[0] + m12 * qdd[1], m12 * qdd[0] + m22 * qdd[1]])
    return inertia + coriolis + gravity + np.asarray(viscous) * qd


def path(s):
    """q(s), q'(s), q''(s) for s in [0, 1]: from (−1.2, 0.3) to (0.9, 1.6) rad, bent once."""
    q0, q1 = np.array([-1.2, 0.3]), np.array([0.9, 1.6])
    bend = np.array([0.4, -0.5])
    q = q0 + s * (q1 - q0) + bend * np.sin(np.pi * s)
    dq = (q1 - q0) + bend * np.pi * np.cos(np.pi * s)
    ddq = -bend * np.pi**2 * np.sin(np.pi * s)
    return q, dq, ddq


def rows(ss, tau_max=TAU_MAX, viscous=(0.0, 0.0)):
    """The rows a, b, c, d, each (N, 4), at the stage points `ss`: τ at a unit of s̈, of ṡ² and of
    ṡ (the others zero) less g(q), bounded above and below by ±τmax per joint."""
    a, b, c, d = (np.zeros((len(ss), 4)) for _ in range(4))
    zero = np.zeros(2)
    for n, s in enumerate(ss):
        q, dq, ddq = path(s)
        gravity = inverse_dynamics(q, zero, zero)
        per_sddot = inverse_dynamics(q, zero, dq) - gravity
        per_sdot2 = inverse_dynamics(q, dq, ddq) - gravity
        per_sdot = np.asarray(viscous) * dq
        for i in range(2):
            for side, k in ((1.0, 2 * i), (-1.0, 2 * i + 1)):
                a[n, k] = side * per_sddot[i]
                b[n, k] = side * per_sdot2[i]
                d[n, k] = side * per_sdot[i]
                c[n, k] = side * gravity[i] - tau_max[i]
    return a, b, c, d


def problem(stages, viscous=(0.0, 0.0), grid=None):
    """The arm's problem on `stages` stage points, from rest to rest."""
    ss = np.linspace(0.0, 1.0, stages)
    a, b, c, d = rows(ss, viscous=viscous)
    return phasedp.Problem(
        ss, a, b, c, d, start=(0.0, 0.0), goal=(1.0, 0.0, 0.0), sdot_range=(0.0, 20.0), grid=grid
    )


def toppra_duration(stages):
    """TOPP-RA's duration on the same path (a spline through 200 of its points) and limits."""
    import toppra
    import toppra.algorithm as algo
    import toppra.constraint as constraint

    way = np.linspace(0.0, 1.0, 200)
    spline = toppra.SplineInterpolator(way, np.array([path(s)[0] for s in way]))
    limits = np.vstack([-TAU_MAX, TAU_MAX]).T
    torque = constraint.JointTorqueConstraint(inverse_dynamics, limits, np.zeros(2))
    grid = np.linspace(0.0, 1.0, stages)
    instance = algo.TOPPRA([torque], spline, gridpoints=grid, parametrizer="ParametrizeConstAccel")
    t = time.perf_counter()
    trajectory = instance.compute_trajectory(0, 0)
    return trajectory.duration, time.perf_counter() - t, spline, torque


def main():
    print("| solver | stages | T (s) | wall (s) | check |")
    print("| --- | --- | --- | --- | --- |")
    for stages in (1001, 4001):
        t = time.perf_counter()
        plan = phasedp.plan(problem(stages))
        wall = time.perf_counter() - t
        print(f"| phasedp plan | {stages} | {plan.duration_s:.9f} | {wall:.3f} | {plan.constraint_check:.1e} |")
        duration, wall, spline, torque = toppra_duration(stages)
        print(f"| TOPP-RA (TOPPRA, Seidel) | {stages} | {duration:.9f} | {wall:.3f} | |")
        converted = phasedp.plan(phasedp.Problem.from_toppra(spline, [torque], stages))
        print(f"| phasedp plan on toppra's rows | {stages} | {converted.duration_s:.9f} | | |")
    for damping in (2.0, 5.0):
        plan = phasedp.plan(problem(2001, viscous=(damping, damping)))
        print(
            f"| phasedp plan, viscous friction {damping} N·m·s | 2001 | {plan.duration_s:.9f} | "
            f"| {plan.constraint_check:.1e} |"
        )


if __name__ == "__main__":
    main()

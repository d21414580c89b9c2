"""`Problem.from_toppra`: toppra's paths and constraints as a Problem of rows (toppra optional)."""


def from_toppra(path, constraints, stages, start_sdot=0.0, goal_sdot=0.0, sdot_max=None):
    """A Problem from a toppra path and its constraints, through toppra's canonical linear form.

    Each constraint gives, at the stage points, ``F·(a·s̈ + b·ṡ² + c) <= g`` (and bounds on s̈ and
    on ṡ²); every row of ``F`` becomes one row ``(F·a)·s̈ + (F·b)·ṡ² + (F·c − g) <= 0``. The
    stage points are ``stages`` equal steps over the path; between them the rows are linear in
    s (the problem's definition), so more stages follow the path more closely. The start and the
    goal are at rest unless ``start_sdot``/``goal_sdot`` say otherwise; the ṡ axis reaches
    ``sdot_max`` (default: 1.2 times the largest velocity the bounds on ṡ² allow, or 10).
    Needs toppra (``pip install ./python[toppra]``).
    """
    import numpy as np

    ss = np.linspace(path.path_interval[0], path.path_interval[1], int(stages))
    a_rows, b_rows, c_rows = [], [], []
    xmax = []
    for constraint in constraints:
        a, b, c, F, g, ubound, xbound = constraint.compute_constraint_params(path, ss)
        if a is not None:
            F = np.asarray(F, dtype=float)
            g = np.asarray(g, dtype=float)
            if F.ndim == 2:
                F = np.broadcast_to(F, (len(ss),) + F.shape)
                g = np.broadcast_to(g, (len(ss),) + g.shape)
            a_rows.append(np.einsum("nkm,nm->nk", F, a))
            b_rows.append(np.einsum("nkm,nm->nk", F, b))
            c_rows.append(np.einsum("nkm,nm->nk", F, c) - g)
        if ubound is not None:
            ubound = np.asarray(ubound, dtype=float)
            ones = np.ones((len(ss), 1))
            a_rows.append(np.hstack([ones, -ones]))
            b_rows.append(np.zeros((len(ss), 2)))
            c_rows.append(np.stack([-ubound[:, 1], ubound[:, 0]], axis=1))
        if xbound is not None:
            xbound = np.asarray(xbound, dtype=float)
            a_rows.append(np.zeros((len(ss), 1)))
            b_rows.append(np.ones((len(ss), 1)))
            c_rows.append(-xbound[:, 1:2])
            xmax.append(xbound[:, 1])
    if not a_rows:
        raise ValueError("constraints: toppra gave no rows; pass toppra constraint objects")
    a, b, c = (np.hstack(rows) for rows in (a_rows, b_rows, c_rows))
    if sdot_max is None:
        sdot_max = 1.2 * float(np.sqrt(np.min(np.vstack(xmax), axis=0).max())) if xmax else 10.0
    from . import Problem

    return Problem(
        ss,
        a,
        b,
        c,
        start=(ss[0], start_sdot),
        goal=(ss[-1], goal_sdot, goal_sdot),
        sdot_range=(0.0, sdot_max),
    )



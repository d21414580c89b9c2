"""phasedp from Python: the same arrays and summaries as the CLI, independent truths, bad input,
the GIL released, Ctrl-C. Run with `pytest python/tests` after `pip install ./python`."""

import csv
import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import phasedp

REPO = Path(__file__).resolve().parents[2]


def cli_binary():
    """The CLI to compare with: $PHASEDP_BIN, else the release build of the repository."""
    path = Path(os.environ.get("PHASEDP_BIN", REPO / "target" / "release" / "phasedp"))
    if not path.exists():
        if os.environ.get("CI"):
            pytest.fail(f"the CLI binary {path} is missing (cargo build --release first)")
        pytest.skip(f"the CLI binary {path} is missing")
    return path


def run_cli(tmp_path, *args):
    out = subprocess.run(
        [str(cli_binary()), *args, "--quiet"], cwd=tmp_path, capture_output=True, text=True
    )
    assert out.returncode == 0, out.stderr
    return out


def summary(path):
    return json.loads((path / "summary.json").read_text())


def untimed(s):
    s = json.loads(json.dumps(s))
    s.pop("timings_s", None)
    return s


def small():
    return phasedp.Scenario().with_values({"grid.size": [65, 73]})


def assert_same(a, b):
    assert a.shape == b.shape and a.dtype == b.dtype, (a.shape, a.dtype, b.shape, b.dtype)
    assert np.array_equal(a, b, equal_nan=a.dtype.kind == "f")


def test_every_entry_point_equals_the_cli_files(tmp_path):
    grid = ["--grid", "65x73", "--backend", "cpu"]
    sc = small()

    run_cli(tmp_path, "cone", *grid, "--out", "cone")
    c = phasedp.cone(sc, backend="cpu")
    assert_same(c.lower, np.load(tmp_path / "cone/lower.npy"))
    assert_same(c.upper, np.load(tmp_path / "cone/upper.npy"))
    assert_same(c.feasible, np.load(tmp_path / "cone/feasible.npy").astype(bool))
    assert untimed(c.summary) == untimed(summary(tmp_path / "cone"))

    run_cli(tmp_path, "solve", *grid, "--out", "solve")
    s = phasedp.solve(sc, backend="cpu")
    assert_same(s.value, np.load(tmp_path / "solve/cost_to_go.npy"))
    assert_same(s.policy, np.load(tmp_path / "solve/policy.npy"))
    assert s.policy_palm.shape == s.policy.shape + (2,)
    assert_same(s.policy_palm, np.load(tmp_path / "solve/policy_palm.npy"))
    assert np.array_equal(np.isnan(s.policy_palm[..., 0]), np.isnan(s.policy))
    assert untimed(s.summary) == untimed(summary(tmp_path / "solve"))
    traj = np.genfromtxt(tmp_path / "solve/trajectory.csv", delimiter=",", names=True)
    for name in ["t", "theta", "theta_dot", "theta_ddot"]:
        assert np.array_equal(s.trajectory[name], traj[name], equal_nan=True), name
    s.save(tmp_path / "py-solve")
    for f in ["cost_to_go.npy", "policy.npy", "policy_palm.npy", "trajectory.csv"]:
        assert (tmp_path / "py-solve" / f).read_bytes() == (tmp_path / "solve" / f).read_bytes()

    run_cli(tmp_path, "reach", *grid, "--out", "reach")
    r = phasedp.reach(sc, backend="cpu")
    assert_same(r.time_to_go, np.load(tmp_path / "reach/time_to_go.npy"))
    assert_same(r.time_to_come, np.load(tmp_path / "reach/time_to_come.npy"))
    assert_same(r.funnel, np.load(tmp_path / "reach/funnel.npy").astype(bool))
    assert untimed(r.summary) == untimed(summary(tmp_path / "reach"))

    run_cli(tmp_path, "plan", "--backend", "cpu", "--out", "plan")
    p = phasedp.plan(phasedp.Scenario())
    assert untimed(p.summary) == untimed(summary(tmp_path / "plan"))
    table = np.genfromtxt(tmp_path / "plan/plan.csv", delimiter=",", names=True, dtype=None, encoding="utf-8")
    assert np.array_equal(p.trajectory["theta"], table["theta"])
    assert p.trajectory["mode"] == list(table["mode"])
    family = np.genfromtxt(tmp_path / "plan/palm_family.csv", delimiter=",", names=True)
    first = family[family["member"] == 0]
    assert np.array_equal(p.members[0]["palm_x"], first["palm_x"])

    run_cli(tmp_path, "sweep", "--vary", "contact.friction=1.3:1.7:3", *grid, "--out", "sweep")
    w = phasedp.sweep(sc, vary={"contact.friction": (1.3, 1.7, 3)}, backend="cpu")
    with open(tmp_path / "sweep/sweep.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert list(w.table) == list(rows[0])
    for name in rows[0]:
        if name != "wall_s":
            column = np.array([float(r[name]) if r[name] else np.nan for r in rows])
            assert np.array_equal(np.asarray(w.table[name], dtype=float), column, equal_nan=True), name
    assert untimed(w.summary) == untimed(summary(tmp_path / "sweep"))


def test_start_cost_approaches_the_exact_optimum_and_the_plan_equals_it():
    exact = phasedp.optimum(phasedp.Scenario())
    errors = []
    for n in [129, 257, 513]:
        s = phasedp.solve(phasedp.Scenario().with_values({"grid.size": [n, n]}), backend="cpu")
        errors.append(s.start_cost_s / exact - 1)
    assert all(e > 0 for e in errors), errors
    assert errors[0] > errors[1] > errors[2], errors
    assert errors[2] < 0.01, errors
    p = phasedp.plan(phasedp.Scenario())
    assert abs(p.duration_s / exact - 1) < 1e-6


def test_an_unreachable_goal_says_why_and_t_star_is_the_exact_optimum():
    sc = phasedp.Scenario().with_values({"block.length": 0.15, "block.width": 0.05, "grid.size": [65, 65]})
    s = phasedp.solve(sc, backend="cpu")
    assert s.start_cost_s is None and s.t_star_s is None
    assert "μ > l/w" in s.unreachable_reason
    assert s.summary["unreachable_reason"] == s.unreachable_reason
    r = phasedp.reach(sc, backend="cpu")
    assert r.summary["budget_s"] is None and "μ > l/w" in r.summary["unreachable_reason"]
    ok = phasedp.solve(phasedp.Scenario().with_values({"grid.size": [129, 129]}), backend="cpu")
    assert ok.unreachable_reason is None and "unreachable_reason" not in ok.summary
    assert abs(ok.t_star_s / phasedp.optimum(phasedp.Scenario()) - 1) < 1e-12
    assert ok.start_cost_s > ok.t_star_s


def test_a_slide_of_a_given_distance():
    sc = phasedp.Scenario().with_values({"contact.friction": 1.3})
    p = phasedp.plan(sc, slide_distance=0.01)
    assert abs(abs(p.summary["slide"]["distance_m"]) - 0.01) < 1e-9
    sliding = p.summary["physics_check"]["per_member"][-1]
    assert sliding["passed"] and abs(abs(sliding["simulated_slide_m"]) - 0.01) < 1e-4
    with pytest.raises(ValueError, match="slide_distance="):
        phasedp.plan(phasedp.Scenario(), slide_distance=-1.0)


def test_extrapolation_is_closer_to_the_exact_optimum():
    sc = phasedp.Scenario().with_values({"grid.size": [513, 513]})
    s = phasedp.solve(sc, backend="cpu", extrapolate=True)
    e = s.summary["extrapolation"]
    exact = phasedp.optimum(phasedp.Scenario())
    assert e["grids"] == [[513, 513], [257, 257]]
    assert abs(s.start_cost_s / exact - 1) < 0.25 * abs(e["fine_start_cost_s"] / exact - 1)
    with pytest.raises(ValueError, match="extrapolate="):
        phasedp.solve(phasedp.Scenario().with_values({"grid.size": [64, 64]}), extrapolate=True)


def test_time_to_come_is_zero_at_the_start():
    sc = small()
    r = phasedp.reach(sc, backend="cpu")
    theta, theta_dot = phasedp.grid_axes(sc)
    j = int(np.argmin(abs(theta_dot - 0.0)))
    assert r.time_to_come[j, 0] == 0.0
    assert r.time_to_go[j, 0] > 0.2


def cone_bounds(s, theta, theta_dot):
    """[L, U] from docs/model.md sections 3-4, by enumerating the polygon's candidate vertices:
    an independent numpy implementation (no code of the engine)."""
    l, w = s["block"]["length"], s["block"]["width"]
    mu, g = s["contact"]["friction"], s["world"]["gravity"]
    a1, a2 = s["palm"]["max_accel"]
    d = 0.5 * math.hypot(l, w)
    beta = math.atan2(w, l)
    r = d * np.array([math.cos(theta + beta), math.sin(theta + beta)])
    n = d * np.array([-math.sin(theta + beta), math.cos(theta + beta)])
    k = 3.0 / (4.0 * d * d)
    m = np.eye(2) - k * np.outer(n, n)  # f/m = M s
    h = [m.T @ np.array([-1.0, mu]), m.T @ np.array([1.0, mu])]  # h·s >= 0
    c0 = -theta_dot**2 * r + np.array([0.0, g])
    lo, hi = c0 - [a1, a2], c0 + [a1, a2]
    candidates = [np.array([x, y]) for x in (lo[0], hi[0]) for y in (lo[1], hi[1])]
    candidates.append(np.zeros(2))
    for hv in h:
        for axis in (0, 1):
            for value in (lo[axis], hi[axis]):
                other = 1 - axis
                if abs(hv[other]) > 1e-15:
                    p = np.zeros(2)
                    p[axis] = value
                    p[other] = -hv[axis] * value / hv[other]
                    candidates.append(p)
    tol = 1e-9 * (1 + np.abs(c0).sum() + a1 + a2)
    inside = [
        p
        for p in candidates
        if lo[0] - tol <= p[0] <= hi[0] + tol
        and lo[1] - tol <= p[1] <= hi[1] + tol
        and all(hv @ p >= -tol for hv in h)
    ]
    if not inside:
        return None
    acc = [-k * (n @ p) for p in inside]
    return min(acc), max(acc)


def test_array_orientation_matches_grid_axes_and_the_closed_form():
    sc = phasedp.Scenario().with_values({"grid.size": [41, 57]})
    c = phasedp.cone(sc, backend="cpu")
    theta, theta_dot = phasedp.grid_axes(sc)
    assert c.lower.shape == (57, 41) and theta.shape == (41,) and theta_dot.shape == (57,)
    assert theta[0] == 0.0 and abs(theta[-1] - math.pi / 2) < 1e-12
    assert theta_dot[0] == -20.0 and theta_dot[-1] == 20.0
    s = sc.to_dict()
    rng = np.random.default_rng(7)
    checked = 0
    for _ in range(60):
        i, j = int(rng.integers(41)), int(rng.integers(57))
        want = cone_bounds(s, theta[i], theta_dot[j])
        assert c.feasible[j, i] == (want is not None), (i, j)
        if want is not None:
            scale = 1e-4 * (1 + abs(want[0]) + abs(want[1]))
            assert abs(c.lower[j, i] - want[0]) < scale and abs(c.upper[j, i] - want[1]) < scale
            checked += 1
    assert checked > 20
    # The value is not symmetric in θ̇: its row j is θ̇_j (braking into the goal from above).
    v = phasedp.solve(sc, backend="cpu").value
    jg = int(np.argmin(abs(theta_dot - 0.5)))
    assert v[jg, -1] == 0.0  # (θ = π/2, θ̇ = 0.5) is in the goal set
    assert v[int(np.argmin(abs(theta_dot + 0.5))), -1] > 0.0


@pytest.mark.parametrize(
    "values, key",
    [
        ({"contact.frction": 1.3}, "contact.frction"),
        ({"contact.friction": "abc"}, "contact.friction"),
        ({"contact.friction": True}, "contact.friction"),
        ({"contact.friction": float("nan")}, "contact.friction"),
        ({"grid.size": [1024]}, "grid.size"),
        ({"grid.size": [1048576, 1048576]}, "1048576"),
        ({"dp.controls": 1}, "dp.controls"),
        ({"margin.speed": -0.5}, "margin.speed"),
        ({"margin.speed": 25.0}, "margin.speed"),
    ],
)
def test_bad_input_raises_value_error_naming_it(values, key):
    with pytest.raises(ValueError, match=key.replace(".", r"\.")) as e:
        sc = phasedp.Scenario().with_values(values)
        phasedp.solve(sc, backend="cpu")
    assert "\n" not in str(e.value)
    # The interpreter survives and a later call works.
    assert phasedp.solve(small(), backend="cpu").start_cost_s > 0.2


def test_values_are_converted_strictly_and_bounded():
    import itertools
    import numpy as np

    deep = [1.0]
    for _ in range(10_000):
        deep = [deep]
    selfish = [1.0]
    selfish.append(selfish)
    for value in [
        np.bool_(True),
        True,
        b"AA",
        {"a": 1},
        {1.0, 2.0},
        frozenset([1.0]),
        itertools.count(),
        (x for x in [1.0, 2.0]),
        deep,
        selfish,
        [[65, 65]],
        list(range(1000)),
        np.zeros((2, 2)),
    ]:
        with pytest.raises(ValueError, match=r"grid\.size"):
            phasedp.Scenario().with_values({"grid.size": value})
    with pytest.raises(TypeError, match="values"):
        phasedp.Scenario().with_values({5: 1.0})
    # What a user means still works: ints, floats, numpy scalars, tuples, 1-D arrays.
    s = phasedp.Scenario().with_values(
        {"grid.size": np.array([65, 33]), "contact.friction": np.float64(1.4), "dp.controls": np.int32(5)}
    )
    assert s.to_dict()["grid"]["size"] == [65, 33]
    assert phasedp.Scenario().with_values({"grid.size": (33, 65)}).to_dict()["grid"]["size"] == [33, 65]


def test_devices_and_fifos_are_refused_at_once(tmp_path):
    import os

    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    for path, word in [(fifo, "FIFO"), ("/dev/zero", "device")]:
        with pytest.raises(ValueError, match=word):
            phasedp.Scenario.load(str(path))


def test_progress_is_checked_and_called_by_every_job():
    for job in [
        lambda p: phasedp.cone(small(), backend="cpu", progress=p),
        lambda p: phasedp.plan(phasedp.Scenario(), family=1, progress=p),
        lambda p: phasedp.solve(small(), backend="cpu", progress=p),
    ]:
        with pytest.raises(TypeError, match="progress"):
            job(5)
        calls = []
        job(lambda done, total: calls.append((done, total)))
        assert calls, "progress was never called"


def test_bad_options_raise_value_error():
    for call, name in [
        (lambda: phasedp.solve(small(), method="newton"), "newton"),
        (lambda: phasedp.solve(small(), backend="tpu"), "tpu"),
        (lambda: phasedp.solve(small(), dt=0.01), "dt="),
        (lambda: phasedp.reach(small(), budget=-1.0, backend="cpu"), "budget="),
        (lambda: phasedp.plan(phasedp.Scenario(), duration=1e9), "duration="),
        (lambda: phasedp.sweep(small(), vary={"contact.friction": (1, 2, 10**10)}), "COUNT"),
        (lambda: phasedp.Scenario.load("/nonexistent.toml"), "nonexistent"),
        # A negative whole number: a ValueError naming the keyword, not an OverflowError.
        (lambda: phasedp.plan(phasedp.Scenario(), family=-1), "family="),
        (lambda: phasedp.solve(small(), max_passes=-1), "max_passes="),
        (lambda: phasedp.execute(phasedp.Scenario(), trials=-3), "trials="),
        # Beyond 2^63 (and beyond 2^64): the same, not the binding's OverflowError.
        (lambda: phasedp.plan(phasedp.Scenario(), family=2**64), "family="),
        (lambda: phasedp.execute(phasedp.Scenario(), seed=2**70), "seed="),
        (lambda: phasedp.solve(small(), max_passes=-(10**40)), "max_passes="),
    ]:
        with pytest.raises(ValueError, match=name) as e:
            call()
        # The keyword as Python spells it, never a command-line flag.
        assert " --" not in str(e.value) and "`--" not in str(e.value), str(e.value)


def test_a_schedule_is_converted_strictly_and_names_itself():
    sc = small()
    for rows, error in [
        ("/dev/zero", TypeError),  # a path is not a list of rows
        ({0.0: 0.5}, TypeError),
        ([(0.0, True)], TypeError),  # a bool is not a number
        ([(0.0, 0.5, 1.0)], ValueError),
        ([0.5], TypeError),
        ([(0.0, float("nan"))], ValueError),
    ]:
        with pytest.raises(error, match="schedule=") as e:
            phasedp.plan(sc, schedule=rows, family=1)
        assert " --" not in str(e.value), str(e.value)
    # A list of pairs, or an array of two columns, is a schedule: one member more.
    without = len(phasedp.plan(sc, family=1).members)
    for rows in ([(0.0, 0.2), (1.0, 0.9)], np.array([[0.0, 0.2], [1.0, 0.9]])):
        r = phasedp.plan(sc, schedule=rows, family=1)
        assert len(r.members) == without + 1


def test_progress_is_called_and_its_exception_stops_the_solve():
    calls = []
    phasedp.solve(small(), backend="cpu", method="value-iteration", progress=lambda d, t: calls.append((d, t)))
    assert calls and calls[-1][0] >= 2 and all(t == 100000 for _, t in calls)

    def stop(done, total):
        raise RuntimeError("stop here")

    with pytest.raises(RuntimeError, match="stop here"):
        phasedp.solve(small(), backend="cpu", method="value-iteration", progress=stop)


def test_the_gil_is_released_during_a_solve():
    sc = phasedp.Scenario().with_values({"grid.size": [513, 513]})
    phasedp.solve(sc, backend="cpu")  # warm
    t = time.perf_counter()
    phasedp.solve(sc, backend="cpu")
    phasedp.solve(sc, backend="cpu")
    sequential = time.perf_counter() - t

    spans = []

    def one():
        a = time.perf_counter()
        phasedp.solve(sc, backend="cpu")
        spans.append((a, time.perf_counter()))

    threads = [threading.Thread(target=one) for _ in range(2)]
    t = time.perf_counter()
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    parallel = time.perf_counter() - t
    print(f"two solves at 513²: one after the other {sequential:.3f} s, two threads {parallel:.3f} s")
    (a0, e0), (a1, e1) = spans
    assert max(a0, a1) < min(e0, e1), "the two solves did not overlap"

    # A pure-Python thread keeps running while a solve runs.
    ticks = []
    done = threading.Event()

    def ticker():
        while not done.is_set():
            ticks.append(time.perf_counter())
            time.sleep(0.001)

    th = threading.Thread(target=ticker)
    th.start()
    a = time.perf_counter()
    phasedp.solve(sc, backend="cpu")
    e = time.perf_counter()
    done.set()
    th.join()
    inside = [x for x in ticks if a < x < e]
    # Held, the ticker would not run at all; released, it ticks about once a millisecond.
    assert len(inside) >= 20, (len(inside), e - a)


def test_ctrl_c_interrupts_a_long_solve(tmp_path):
    code = (
        "import phasedp\n"
        "sc = phasedp.Scenario().with_values({'grid.size': [1025, 1025]})\n"
        "print('start', flush=True)\n"
        "phasedp.solve(sc, method='value-iteration', backend='cpu', max_passes=100000, tolerance=1e-30)\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "start"
    time.sleep(1.5)
    proc.send_signal(signal.SIGINT)
    try:
        _, err = proc.communicate(timeout=30)
    except subprocess.TimeoutExpired:
        proc.kill()
        pytest.fail("Ctrl-C did not stop the solve")
    assert proc.returncode != 0
    assert "KeyboardInterrupt" in err, err


def test_scenario_round_trips(tmp_path):
    sc = phasedp.Scenario().with_values({"contact.friction": 1.3, "palm.max_accel.0": 12})
    d = sc.to_dict()
    assert d["contact"]["friction"] == 1.3 and d["palm"]["max_accel"] == [12.0, 5.0]
    (tmp_path / "s.toml").write_text("[contact]\nfriction = 1.3\n[palm]\nmax_accel = [12.0, 5.0]\n")
    assert phasedp.Scenario.load(tmp_path / "s.toml") == sc


def test_execute_closes_the_loop_and_equals_the_cli(tmp_path):
    sc = phasedp.Scenario().with_values({"grid.size": [65, 65]})
    r = phasedp.execute(sc, duration=1.0)
    assert r.success_rate == 1.0
    assert len(r.runs) == 7
    for run in r.runs:
        assert run["succeeded"] and not run["lifted_off"]
        # The executed angle follows the planned one to within 1e-3 rad throughout.
        assert np.max(np.abs(run["theta"] - run["theta_plan"])) <= 1e-3
        assert run["theta"][-1] >= sc.to_dict()["goal"]["theta_min"]
    # Open loop, errors grow like an inverted pendulum's (order 10 /s for this block).
    assert 3.0 < r.growth_rate_per_s < 50.0
    r.save(tmp_path / "py")
    run_cli(tmp_path, "execute", "--duration", "1", "--grid", "65x65", "--out", "cli")
    py = json.loads((tmp_path / "py" / "summary.json").read_text())
    cli = json.loads((tmp_path / "cli" / "summary.json").read_text())
    assert py["execution"]["per_run"] == cli["execution"]["per_run"]


def test_execute_names_bad_keywords_in_python_words():
    sc = phasedp.Scenario().with_values({"grid.size": [65, 65]})
    with pytest.raises(ValueError, match="period="):
        phasedp.execute(sc, duration=1.0, period=0.0)
    with pytest.raises(ValueError, match="model_error="):
        phasedp.execute(sc, duration=1.0, model_error={"contact.frction": -0.05})
    with pytest.raises(ValueError, match="controller="):
        phasedp.execute(sc, controller="pid")


def test_ctrl_c_in_the_first_long_call_of_a_process_is_a_keyboard_interrupt():
    # The first call of a fresh process, interrupted while it runs: a KeyboardInterrupt (it was
    # a PanicException from NumPy's capsule import), and the process goes on.
    import signal
    import subprocess
    import sys
    import time

    code = (
        "import phasedp\n"
        "sc = phasedp.Scenario().with_values({'grid.size': [2049, 2049]})\n"
        "print('ready', flush=True)\n"
        "try:\n"
        "    phasedp.reach(sc, backend='cpu')\n"
        "    print('finished', flush=True)\n"
        "except KeyboardInterrupt:\n"
        "    print('interrupted', flush=True)\n"
        "print('alive', flush=True)\n"
    )
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "ready"
    time.sleep(0.3)
    p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=120)
    # A fast machine may finish first; what it must never do is panic.
    assert "PanicException" not in err, err
    assert out.split() in (["interrupted", "alive"], ["finished", "alive"]), (out, err)


def capped_integrator(**changes):
    """|s̈| <= 1 and ṡ <= 0.5 over s in [0, 1], rest to rest: T = 1/0.5 + 0.5/1 = 2.5 s."""
    arrays = dict(
        s=[0.0, 1.0],
        a=[[1.0, -1.0, 0.0]] * 2,
        b=[[0.0, 0.0, 1.0]] * 2,
        c=[[-1.0, -1.0, -0.25]] * 2,
        start=(0.0, 0.0),
        goal=(1.0, 0.0, 0.0),
        sdot_range=(0.0, 0.6),
        grid=(257, 129),
    )
    arrays.update(changes)
    s, a, b, c = (arrays.pop(k) for k in ("s", "a", "b", "c"))
    return phasedp.Problem(s, a, b, c, **arrays)


def test_a_problem_of_rows_solves_to_its_closed_form_and_equals_the_cli(tmp_path):
    problem = capped_integrator()
    assert problem.bounds(0.5, 0.0) == (-1.0, 1.0)
    assert problem.bounds(0.5, 0.55) is None
    r = phasedp.solve(problem, backend="cpu")
    assert 2.5 - 1e-5 <= r.start_cost_s <= 2.5 * 1.02
    assert r.policy_palm is None and r.t_star_s is None
    assert set(r.trajectory) == {"t", "s", "s_dot", "s_ddot"}
    assert r.summary["problem"]["rows"] == 3
    cone = phasedp.cone(problem, backend="cpu")
    assert cone.lower.shape == (129, 257)
    # The file round trip, and the CLI on the saved file writes the same cost-to-go.
    path = tmp_path / "capped.npz"
    problem.save(path)
    assert phasedp.Problem.load(path) == problem
    saved = np.load(path)
    assert saved["a"].shape == (2, 3) and list(saved["grid"]) == [257, 129]
    run_cli(tmp_path, "solve", "--problem", str(path), "--backend", "cpu", "--out", "cli")
    assert_same(np.load(tmp_path / "cli" / "cost_to_go.npy"), r.value)
    assert untimed(summary(tmp_path / "cli"))["start_cost_s"] == untimed(r.summary)["start_cost_s"]


@pytest.mark.parametrize(
    "changes, words",
    [
        (dict(s=[0.0, 0.0]), "array `s` must be strictly increasing"),
        (dict(b=[[0.0, 1.0]] * 2), "array `b` has shape (2, 2)"),
        (dict(start=(0.0, 0.55)), "outside the cone"),
        (dict(c=[[-1.0, float("nan"), -0.25]] * 2), "array `c` holds NaN"),
        (dict(a="abc"), "a: must be an array of numbers"),
        (dict(grid=(1.5, 3)), "array `grid`"),
    ],
)
def test_a_bad_problem_raises_value_error_naming_the_array(changes, words):
    with pytest.raises(ValueError) as e:
        capped_integrator(**changes)
    assert words in str(e.value)


def test_cone_and_solve_say_what_they_take():
    with pytest.raises(TypeError, match="phasedp.Scenario or a phasedp.Problem"):
        phasedp.solve("canonical")


def test_the_plan_of_a_problem_is_grid_free_and_checked(tmp_path):
    plan = phasedp.plan(capped_integrator())
    assert abs(plan.duration_s - 2.5) < 1e-8
    assert [round(p["s"], 6) for p in plan.switch_points] == [0.125, 0.875]
    assert plan.constraint_check <= 1e-9
    assert set(plan.trajectory) == {"t", "s", "s_dot", "s_ddot", "s_ddot_slope"}
    files = {p.name for p in plan.save(tmp_path / "plan")}
    assert {"plan.csv", "plan.png", "summary.json"} <= files
    # A given duration: accelerate, cruise at v, brake; T = v + 1/v.
    slow = phasedp.plan(capped_integrator(), duration=3.0)
    cruise = (3.0 - 5.0**0.5) / 2.0
    assert abs(slow.duration_s - 3.0) < 1e-9
    assert abs(slow.summary["plan"]["cruise_speed"] / cruise - 1.0) < 1e-7
    assert slow.trajectory["s_dot"].max() <= cruise * (1.0 + 1e-7)
    with pytest.raises(ValueError, match="duration=.*optimum"):
        phasedp.plan(capped_integrator(), duration=2.4)
    with pytest.raises(ValueError, match="family="):
        phasedp.plan(capped_integrator(), family=3)


def test_reach_of_a_problem_has_the_funnel_and_the_problem_in_its_summary():
    r = phasedp.reach(capped_integrator(), backend="cpu")
    assert r.summary["problem"]["rows"] == 3
    assert 2.5 - 1e-5 <= r.summary["start_cost_s"] <= 2.5 * 1.02
    assert r.funnel.any() and r.time_to_go.shape == (129, 257)


def test_a_torque_limited_arm_agrees_with_toppra_and_takes_viscous_friction():
    """The 2-link arm of python/examples/arm_torque.py: phasedp's plan converges in the stage
    count, TOPP-RA (another method: collocation at the stage points) approaches it at first order,
    toppra's own rows of the same path give the same plan, and a viscous term (d·ṡ, which
    TOPP-RA cannot hold) slows it, with the DP's V(start) above it by no more than the grid's
    error."""
    toppra = pytest.importorskip("toppra")
    assert toppra
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "examples"))
    import arm_torque as arm

    coarse = phasedp.plan(arm.problem(1001)).duration_s
    fine = phasedp.plan(arm.problem(4001)).duration_s
    assert abs(coarse / fine - 1) < 1e-6, (coarse, fine)
    for stages, tolerance in ((1001, 5e-4), (4001, 1e-4)):
        duration, _, spline, torque = arm.toppra_duration(stages)
        assert abs(duration / fine - 1) < tolerance, (stages, duration, fine)
        converted = phasedp.plan(phasedp.Problem.from_toppra(spline, [torque], stages)).duration_s
        assert abs(converted / fine - 1) < 1e-6, (stages, converted, fine)
    damped = arm.problem(2001, viscous=(2.0, 2.0), grid=(257, 257))
    damped_plan = phasedp.plan(damped)
    slower = damped_plan.duration_s
    assert slower > 1.05 * fine
    # The d·ṡ term makes the cone change as √s next to rest; the samples there hold the rows
    # (4.6e-7 before the windows near rest could be split past 24 halvings; 2e-9 after).
    assert damped_plan.constraint_check < 1e-8, damped_plan.constraint_check
    value = phasedp.solve(damped, backend="cpu").summary["start_cost_s"]
    assert slower * (1 - 1e-3) <= value <= slower * 1.03, (value, slower)


def test_the_block_as_rows_plans_the_blocks_optimum():
    """Scenario.to_problem: the block's cone after β is eliminated, as rows; its grid-free plan is
    the block's own (RK4 in time along its curves), and a speed margin, which is no row, is
    refused naming the key."""
    sc = phasedp.Scenario()
    problem = sc.to_problem(2001)
    assert problem.rows["a"].shape[0] >= 2001 and problem.start == (0.0, 0.0)
    rows = phasedp.plan(problem).duration_s
    block = phasedp.plan(sc, family=1).duration_s
    assert abs(rows / block - 1) < 1e-6, (rows, block)
    with pytest.raises(ValueError, match="margin.speed"):
        sc.with_values({"margin.speed": 0.5}).to_problem()
    with pytest.raises(ValueError, match="stages="):
        sc.to_problem(1)


def test_the_block_as_rows_solves_to_the_blocks_value():
    """The grid DP on the block as rows (Scenario.to_problem(4097), the same 1025² grid) gives
    the native model's V(start) within 1e-5 relative (measured: equal on the canonical block and
    a narrow one, 6.4e-8 apart at g = 7)."""
    for changes in ({}, {"block.width": 0.09}, {"world.gravity": 7.0}):
        sc = phasedp.Scenario().with_values(changes)
        native = phasedp.solve(sc, backend="cpu").start_cost_s
        rows = phasedp.solve(sc.to_problem(4097), backend="cpu").start_cost_s
        assert native is not None and rows is not None, changes
        assert abs(rows / native - 1) <= 1e-5, (changes, rows, native)


def test_random_toppra_paths_hold_their_rows_between_the_samples():
    """TOPP-RA's usual problem (the random 6-DOF paths of scripts/toppra_compare.py, seed 7, 1001
    stage points): a plan on each, and its constraint check at most 1e-9 on the first twelve
    (measured on the first 100: 98 at most 1e-9, all at most 4e-8; before the switches between
    the envelopes were read by which is the lesser, a brake-to-accelerate switch came 1e-5 early
    at tangent points of the maximum velocity curve and 7 of these 12 read 4e-9…7e-9)."""
    pytest.importorskip("toppra")
    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "scripts"))
    import toppra_compare

    rng = np.random.default_rng(7)
    checks = []
    for _ in range(12):
        path, constraints = toppra_compare.random_path(rng)
        plan = phasedp.plan(phasedp.Problem.from_toppra(path, constraints, 1001))
        assert plan.no_plan_reason is None, plan.no_plan_reason
        checks.append(plan.constraint_check)
    assert max(checks) <= 1e-9, checks


def reread_constraint_check(problem_arrays, trajectory, points=10):
    """The constraint check as summary.json's rule states it, from the plan's columns alone:
    each window read at `points` fractions w (ṡ² the cubic Hermite in s through the samples'
    values and slopes 2·s̈; s̈ the cubic through its values and slopes s_ddot_slope, each slope
    times the window kept between 0 and three times the rise of s̈), the rows linear in s
    between stage points, each row over its scale; then the last sample."""
    s_st, a, b, c, d = (np.asarray(problem_arrays[k], float) for k in ("s", "a", "b", "c", "d"))
    s, v, acc, slope = (np.asarray(trajectory[k]) for k in ("s", "s_dot", "s_ddot", "s_ddot_slope"))
    p, q = slice(0, -1), slice(1, None)
    h = s[q] - s[p]
    rise = acc[q] - acc[p]
    lo, hi = np.minimum(3 * rise, 0), np.maximum(3 * rise, 0)
    with np.errstate(invalid="ignore"):
        m0 = np.where(h > 0, np.clip(slope[p] * h, lo, hi), 0.0)
        m1 = np.where(h > 0, np.clip(slope[q] * h, lo, hi), 0.0)
    w = (np.arange(points) / points)[:, None]
    h00, h10, h01, h11 = 2 * w**3 - 3 * w**2 + 1, w**3 - 2 * w**2 + w, -2 * w**3 + 3 * w**2, w**3 - w**2
    x = h00 * v[p] ** 2 + h10 * 2 * acc[p] * h + h01 * v[q] ** 2 + h11 * 2 * acc[q] * h
    u = h00 * acc[p] + h10 * m0 + h01 * acc[q] + h11 * m1
    at = s[p] + w * h
    at, x, u = (np.append(z.ravel(), last) for z, last in ((at, s[-1]), (x, v[-1] ** 2), (u, acc[-1])))
    i = np.clip(np.searchsorted(s_st, at, side="right"), 1, len(s_st) - 1) - 1
    frac = np.clip((at - s_st[i]) / (s_st[i + 1] - s_st[i]), 0, 1)[:, None]
    row = {k: t[i] + (t[i + 1] - t[i]) * frac for k, t in (("a", a), ("b", b), ("c", c), ("d", d))}
    sd = np.sqrt(np.maximum(x, 0))[:, None]
    terms = [row["a"] * u[:, None], row["b"] * sd**2, row["d"] * sd, row["c"]]
    scale = sum(np.abs(t) for t in terms)
    value = np.where(scale > 0, sum(terms) / np.where(scale > 0, scale, 1), 0.0)
    return value.max()


def test_the_constraint_check_is_what_its_rule_says_read_from_the_plan_alone():
    """A problem with steep and damped rows (a `d·ṡ` term, small `a`): the check recomputed in
    numpy from plan.trajectory by the rule summary.json states equals the plan's own."""
    rng = np.random.default_rng(11)
    stages = np.linspace(0.0, 1.0, 9)
    m = 6
    sign = np.where(np.arange(m) % 2 == 0, 1.0, -1.0)
    a = sign * rng.uniform(0.05, 2.0, (9, m))
    b = rng.uniform(-1.0, 1.0, (9, m))
    c = -rng.uniform(0.5, 3.0, (9, m))
    d = rng.uniform(0.0, 0.5, (9, m))
    cap = np.zeros((9, 1))
    arrays = dict(
        s=stages,
        a=np.hstack([a, cap]),
        b=np.hstack([b, cap + 1.0]),
        c=np.hstack([c, cap - 0.8**2]),
        d=np.hstack([d, cap]),
    )
    problem = phasedp.Problem(
        arrays["s"], arrays["a"], arrays["b"], arrays["c"], d=arrays["d"],
        start=(0.0, 0.0), goal=(1.0, 0.0, 0.0), sdot_range=(0.0, 2.0),
    )
    plan = phasedp.plan(problem)
    assert plan.no_plan_reason is None, plan.no_plan_reason
    again = reread_constraint_check(arrays, plan.trajectory)
    assert abs(again - plan.constraint_check) <= 1e-12, (again, plan.constraint_check)
    assert plan.constraint_check <= 1e-9

"""Type stubs of phasedp: what Python sees of the Rust engine.

Arrays are numpy, shape (ND, NT): row j is θ̇_j (rad/s), column i is θ_i (rad), as the CLI's
.npy files. Every ``summary`` is the dict the CLI writes to summary.json for the same inputs.
Bad input raises ValueError with the CLI's sentence; other failures RuntimeError; Ctrl-C
(KeyboardInterrupt) stops a long call between passes.
"""

import os
import pathlib
from typing import Any, Callable, Dict, List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

__version__: str

Progress = Callable[[int, int], Any]
"""Called as progress(done, total) between passes (total: the pass limit) or sweep points."""

PathLike = Union[str, "os.PathLike[str]"]

class Scenario:
    """Every physical and numerical setting of a run; Scenario() is the canonical one."""

    def __init__(self) -> None: ...
    @staticmethod
    def load(path: PathLike) -> "Scenario":
        """A scenario from a TOML file (the CLI's --config); every key optional."""
    def with_values(self, values: Mapping[str, Union[float, int, Sequence[float]]]) -> "Scenario":
        """A validated copy with --set-style overrides, e.g. {"contact.friction": 1.3,
        "grid.size": [2048, 2048], "palm.max_accel.0": 12}."""
    def to_dict(self) -> Dict[str, Any]:
        """Every resolved value, nested as in the TOML file (summary["scenario"])."""
    def to_problem(self, stages: int = 4001) -> "Problem":
        """The block as a Problem of rows over `stages` stage points (its cone with the margins,
        after β is eliminated); a speed margin is refused (it is not a row)."""

class Problem:
    """A phase-plane problem of constraint rows a·s̈ + b·ṡ² + d·ṡ + c <= 0 (k = 1..m), tabulated
    at the stage points s and linear in s between them; cone and solve take it in place of a
    Scenario. At most 64 rows and 100000 stage points."""

    def __init__(
        self,
        s: npt.ArrayLike,
        a: npt.ArrayLike,
        b: npt.ArrayLike,
        c: npt.ArrayLike,
        d: Optional[npt.ArrayLike] = None,
        *,
        start: Sequence[float],
        goal: Sequence[float],
        sdot_range: Sequence[float],
        grid: Optional[Sequence[int]] = None,
    ) -> None:
        """s (N,) strictly increasing; a, b, c, d (N, m); start (s0, ṡ0) with s0 = s[0]; goal
        (s_goal, ṡ_lo, ṡ_hi); sdot_range the grid's ṡ axis; grid (NT, ND), default 1025 x 1025.
        ValueError naming the array where one is wrong."""
    @staticmethod
    def load(path: PathLike) -> "Problem":
        """The problem in an .npz file (the CLI's --problem)."""
    def save(self, path: PathLike) -> None:
        """Writes an .npz that Problem.load, --problem and numpy.load read."""
    def bounds(self, s: float, sdot: float) -> Optional[Tuple[float, float]]:
        """(L, U) of s̈ at (s, ṡ), or None outside the cone."""
    s: npt.NDArray[np.float64]
    rows: Dict[str, npt.NDArray[np.float64]]
    """a, b, c, d, each (N, m)."""
    start: Tuple[float, float]
    goal: Tuple[float, float, float]
    sdot_range: Tuple[float, float]
    grid: Optional[Tuple[int, int]]

def grid_axes(scenario: Scenario) -> Tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """(theta, theta_dot): the coordinates of the nodes, rad and rad/s."""

def optimum(scenario: Scenario) -> Optional[float]:
    """The exact, grid-free time-optimal duration T* (s) where it is one bang-bang switch."""

class ConeResult:
    lower: npt.NDArray[np.float32]
    """L, rad/s², NaN where rolling contact cannot be kept."""
    upper: npt.NDArray[np.float32]
    """U, rad/s²."""
    feasible: npt.NDArray[np.bool_]
    summary: Dict[str, Any]
    def save(self, dir: PathLike) -> List[pathlib.Path]:
        """Writes lower.npy, upper.npy, feasible.npy, cone.png, summary.json."""

def cone(scenario: Union[Scenario, Problem], backend: str = "auto", progress: Optional[Progress] = None) -> ConeResult:
    """The feasible cone [L, U] of θ̈ at every node; backend "auto" | "gpu" | "cpu"."""

class SolveResult:
    value: npt.NDArray[np.float32]
    """The cost-to-go V, s; inf where the goal cannot be reached."""
    policy: npt.NDArray[np.float32]
    """The chosen θ̈, rad/s²; NaN where there is no control."""
    policy_palm: Optional[npt.NDArray[np.float32]]
    """(ND, NT, 2): the palm acceleration (q̈1, q̈2), m/s², for the policy's θ̈ (β of least |q̈|);
    None for a Problem."""
    start_cost_s: Optional[float]
    """V(start), s: the grid's value."""
    t_star_s: Optional[float]
    """The exact grid-free optimum, s, where the one-switch plan exists."""
    unreachable_reason: Optional[str]
    """Why the goal cannot be reached, or None."""
    trajectory: Dict[str, npt.NDArray[np.float64]]
    """The feedback rollout from the start: t, theta, theta_dot, theta_ddot (a Problem's: t, s,
    s_dot, s_ddot)."""
    summary: Dict[str, Any]
    def save(self, dir: PathLike) -> List[pathlib.Path]:
        """Writes cost_to_go.npy, policy.npy, policy_palm.npy, trajectory.csv, cost_to_go.png, summary.json."""

def solve(
    scenario: Union[Scenario, Problem],
    method: str = "march",
    backend: str = "auto",
    extrapolate: bool = False,
    tolerance: float = 1e-7,
    max_passes: Optional[int] = None,
    dt: Optional[float] = None,
    progress: Optional[Progress] = None,
) -> SolveResult:
    """The time-optimal cost-to-go and feedback controller; method "march" | "value-iteration"
    (dt: value iteration's step, s). extrapolate=True: also solve the nested grid of (N + 1)/2
    nodes per axis (odd sizes) and report Richardson's 2 V_h − V_2h (summary["extrapolation"])."""

class ReachResult:
    time_to_go: npt.NDArray[np.float32]
    time_to_come: npt.NDArray[np.float32]
    funnel: npt.NDArray[np.bool_]
    summary: Dict[str, Any]
    def save(self, dir: PathLike) -> List[pathlib.Path]:
        """Writes time_to_go.npy, time_to_come.npy, funnel.npy, reach.png, summary.json."""

def reach(
    scenario: Union[Scenario, Problem],
    budget: Optional[float] = None,
    budget_factor: float = 1.25,
    method: str = "march",
    backend: str = "auto",
    extrapolate: bool = False,
    progress: Optional[Progress] = None,
) -> ReachResult:
    """Time-to-go, time-to-come and the funnel within budget seconds (or budget_factor × the
    grid's optimum); extrapolate=True as for solve, both fields."""

class PlanResult:
    duration_s: Optional[float]
    switch: Optional[Tuple[float, float]]
    trajectory: Dict[str, Any]
    """plan.csv: t, theta, theta_dot, theta_ddot, alpha, beta_min, beta_max (float64 arrays),
    mode (list of "stick" / "slip")."""
    members: List[Dict[str, Any]]
    """name, passed, check, and the arrays t, palm_x, palm_y, block_x, block_y, theta."""
    physics_check: Dict[str, Any]
    summary: Dict[str, Any]
    def save(self, dir: PathLike) -> List[pathlib.Path]:
        """Writes plan.csv, palm_family.csv, plan.png, palm_family.png, summary.json."""

def plan(
    scenario: Union[Scenario, Problem],
    duration: Optional[float] = None,
    family: int = 5,
    slide: bool = False,
    schedule: Optional[Sequence[Tuple[float, float]]] = None,
    backend: str = "cpu",
    progress: Optional[Progress] = None,
    slide_distance: Optional[float] = None,
    steps: Optional[int] = None,
) -> Union[PlanResult, "ProblemPlanResult"]:
    """A phase-plane plan (time-optimal, or of duration seconds) and its palm family, each member
    checked by the independent physics simulation; slide_distance (m): a plan whose pivot slides
    that far along the palm (as --slide-distance). For a Problem: the grid-free time-optimal
    profile over `steps` equal steps (default 4096), or with `duration` the time-optimal profile
    under a speed cap chosen so that it takes that long (summary["plan"]["cruise_speed"]), a
    ProblemPlanResult."""

class ProblemPlanResult:
    duration_s: Optional[float]
    trajectory: Dict[str, npt.NDArray[np.float64]]
    """t, s, s_dot, s_ddot, s_ddot_slope (ds̈/ds along the arc: the check reads s̈ between the
    samples as the cubic through their values and these slopes; 0 for the DP's rollout)."""
    switch_points: List[Dict[str, Any]]
    """s, sdot, from, to (arcs: accelerate, brake, limit)."""
    constraint_check: Optional[float]
    """The largest row value between the samples, relative to the row's scale."""
    no_plan_reason: Optional[str]
    summary: Dict[str, Any]
    def save(self, dir: PathLike) -> List[pathlib.Path]:
        """Writes plan.csv, plan.png, summary.json."""

class ExecuteResult:
    success_rate: float
    growth_rate_per_s: Optional[float]
    """How fast errors grow along the plan open loop, 1/s."""
    runs: List[Dict[str, Any]]
    """trial, member, reached_goal, succeeded, time_s, max_theta_error_rad, max_slip_m,
    lifted_off, min_normal_force_n, min_friction_margin, and the arrays t, theta, theta_dot,
    theta_plan, palm_x, palm_y, normal_force_n, friction_margin (one value a control period)."""
    summary: Dict[str, Any]
    def save(self, dir: PathLike) -> List[pathlib.Path]:
        """Writes execution.csv, execution.png, summary.json."""

def execute(
    scenario: Scenario,
    duration: Optional[float] = None,
    family: int = 5,
    controller: str = "track",
    period: float = 1e-3,
    delay: float = 0.0,
    trials: int = 1,
    seed: int = 0,
    start_error: Tuple[float, float] = (0.0, 0.0),
    noise: Tuple[float, float] = (0.0, 0.0),
    model_error: Optional[Dict[str, float]] = None,
    limit: bool = False,
    backend: str = "cpu",
    progress: Optional[Progress] = None,
) -> ExecuteResult:
    """Each family member of a plan (with the recommended margins unless limit=True or the
    scenario sets its own) run in closed loop on the independent rigid body without restarts,
    the palm commanded every period from the measured state (as `phasedp execute`)."""

class Tracker:
    plan: Dict[str, npt.NDArray[np.float64]]
    """The plan it tracks: t, theta, theta_dot, theta_ddot."""
    palm: Dict[str, npt.NDArray[np.float64]]
    """The member's open-loop palm motion: t, palm_x, palm_y, palm_vx, palm_vy, palm_ax, palm_ay."""
    scenario: Dict[str, Any]
    period: float
    def command(self, t: float, theta: float, theta_dot: float) -> Optional[Tuple[float, float]]:
        """The palm acceleration (m/s²) to hold for the next period from the measured state."""

def tracker(
    scenario: Scenario,
    duration: Optional[float] = None,
    member: int = 0,
    family: int = 5,
    period: float = 1e-3,
    limit: bool = False,
) -> Tracker:
    """The tracking law of `phasedp execute` for one family member, stepped by the caller."""

class SweepResult:
    table: Dict[str, npt.NDArray[Any]]
    """sweep.csv's columns: point (int64), the keys and numbers (float64, NaN where empty),
    feasible_from_rest (bool)."""
    summary: Dict[str, Any]
    def save(self, dir: PathLike) -> List[pathlib.Path]:
        """Writes sweep.csv, sweep.png, summary.json."""

def sweep(
    scenario: Scenario,
    vary: Mapping[str, Tuple[float, float, int]],
    shard: Optional[Tuple[int, int]] = None,
    method: str = "march",
    backend: str = "auto",
    progress: Optional[Progress] = None,
) -> SweepResult:
    """One or two keys over ranges, {key: (start, stop, count)}, a solve per point."""

"""phasedp: time-optimal planning and reachability for dynamic block tipping, numpy in and out.

The engine is Rust (``phasedp._phasedp``); every call here is that engine's job, run with the
GIL released. Arrays are laid out as the CLI's ``.npy`` files: shape ``(ND, NT)``, row ``j`` is
θ̇_j and column ``i`` is θ_i, so ``plt.imshow(a, origin="lower", extent=[θmin, θmax, θ̇min,
θ̇max])`` shows them the right way up. Bad input raises ``ValueError`` with the CLI's sentence,
other failures ``RuntimeError``; Ctrl-C stops a long solve between passes.
"""

import os as _os
import tempfile as _tempfile

# The software Vulkan driver prints "XDG_RUNTIME_DIR is invalid" on every GPU probe when the
# variable names no directory: point it at a private one before the engine first probes.
if not _os.path.isdir(_os.environ.get("XDG_RUNTIME_DIR", "")):
    _runtime = _os.path.join(_tempfile.gettempdir(), f"phasedp-runtime-{_os.getuid()}")
    try:
        _os.makedirs(_runtime, mode=0o700, exist_ok=True)
        _os.environ["XDG_RUNTIME_DIR"] = _runtime
    except OSError:
        pass

from ._phasedp import (  # noqa: E402
    ConeResult,
    ExecuteResult,
    PlanResult,
    Problem,
    ReachResult,
    Scenario,
    SolveResult,
    SweepResult,
    Tracker,
    __version__,
    cone,
    execute,
    grid_axes,
    optimum,
    plan,
    reach,
    solve,
    sweep,
    tracker,
)



__all__ = [
    "ConeResult",
    "ExecuteResult",
    "PlanResult",
    "Problem",
    "ReachResult",
    "Scenario",
    "SolveResult",
    "SweepResult",
    "Tracker",
    "__version__",
    "cone",
    "execute",
    "grid_axes",
    "optimum",
    "plan",
    "reach",
    "solve",
    "sweep",
    "tracker",
]

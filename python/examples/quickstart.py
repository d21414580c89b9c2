"""The canonical cost-to-go with matplotlib: V(θ, θ̇) in milliseconds with labelled contours,
the infeasible region, the time-optimal trajectory, the start and the goal set.

    python python/examples/quickstart.py [out.png]
"""

import sys

import matplotlib
import matplotlib.patches

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import phasedp  # noqa: E402

out = sys.argv[1] if len(sys.argv) > 1 else "quickstart.png"
sc = phasedp.Scenario().with_values({"grid.size": [513, 513]})
s = phasedp.solve(sc)  # the march, on a GPU if there is one
c = phasedp.cone(sc)
theta, theta_dot = phasedp.grid_axes(sc)
extent = [theta[0], theta[-1], theta_dot[0], theta_dot[-1]]

ms = np.where(np.isfinite(s.value), s.value * 1e3, np.nan)  # V in ms, NaN where unreachable
fig, ax = plt.subplots(figsize=(10, 6.5))
image = ax.imshow(ms, origin="lower", extent=extent, aspect="auto", cmap="viridis")
fig.colorbar(image, ax=ax, label="time to reach the goal V (ms)")
ax.contourf(theta, theta_dot, ~c.feasible, levels=[0.5, 1.5], colors="none", hatches=["///"])
ax.contour(theta, theta_dot, c.feasible, levels=[0.5], colors="grey", linewidths=0.8)
lines = ax.contour(theta, theta_dot, ms, levels=np.arange(25, np.nanmax(ms), 25), colors="white", linewidths=0.7)
ax.clabel(lines, fmt="%.0f ms", fontsize=8)
t = s.trajectory
ax.plot(t["theta"], t["theta_dot"], color="red", lw=2, label=f"time-optimal trajectory, {s.start_cost_s * 1e3:.1f} ms")
start = sc.to_dict()["start"]["state"]
goal = sc.to_dict()["goal"]
ax.plot(*start, "o", color="red", label="start")
ax.add_patch(
    plt.Rectangle(
        (goal["theta_min"], goal["theta_dot"][0]),
        theta[-1] - goal["theta_min"],
        goal["theta_dot"][1] - goal["theta_dot"][0],
        fill=False,
        ec="red",
        lw=2,
        label="goal set",
    )
)
ax.set_xlabel("block angle θ (rad)")
ax.set_ylabel("angular velocity dθ/dt (rad/s)")
ax.set_title(f"Cost-to-go of the canonical scenario, {len(theta)}×{len(theta_dot)} grid (hatched: rolling contact lost)")
handles, _ = ax.get_legend_handles_labels()
handles.append(matplotlib.patches.Patch(fc="white", ec="grey", label="feasible, but the goal cannot be reached"))
ax.legend(handles=handles, loc="lower left")
fig.tight_layout()
fig.savefig(out, dpi=110)
print(f"V(start) = {s.start_cost_s * 1e3:.2f} ms (exact optimum {phasedp.optimum(sc) * 1e3:.2f} ms); wrote {out}")

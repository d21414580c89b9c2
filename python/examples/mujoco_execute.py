"""A plan executed in MuJoCo: the palm and the block built from a phasedp scenario, the palm
driven open loop along a family member's palm motion, then under phasedp's feedback law
(`phasedp.tracker`, the law of `phasedp execute`) through MuJoCo's own stepping.

    pip install ./python mujoco matplotlib
    python python/examples/mujoco_execute.py --duration 0.4 --out out/mujoco

Writes mujoco.png (θ(t) planned, open loop and closed loop; the normal force) and mujoco.json,
and exits 1 unless the closed-loop run stands the block up without lift-off (CI runs it so).

The model: the palm is a heavy box on two slide joints whose position and velocity are set every
MuJoCo step (it moves exactly as commanded: open loop along the plan's palm path, closed loop by
integrating the palm acceleration the tracker holds for each 1 ms period); the block is a box on
x, z slide joints and a hinge about −y (so its angle is phasedp's θ, counter-clockwise), tipping
about its lower left edge. Contacts are stiff (solref 5e-4 s, elliptic cones, μ from the
scenario, 0.1 ms steps).

What MuJoCo's soft contact does at zero margin: its contact solve leaves out the J̇·v term (here
the pivot corner's centripetal acceleration), so a plan that rides the cone's edge exactly (the
zero-margin optimum) lifts off or slides in stock MuJoCo; a plan with margins (phasedp's default
for execution) and the feedback law stand the block up: `--duration 0` (the time-optimal plan with
the recommended margins, 0.2538 s) enters the goal without lift-off for members 0 to 4, the
pivot's travel 0.19 mm, least normal force 0.33–0.41 N (MuJoCo 4.1 from PyPI). The example does
not add the J̇·v term back.
"""

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

import mujoco
import phasedp


def build_model(values):
    l, w = values["block"]["length"], values["block"]["width"]
    m = values["block"]["mass"]
    mu = values["contact"]["friction"]
    g = values["world"]["gravity"]
    xml = f"""
<mujoco model="palm_and_block">
  <option timestep="1e-4" gravity="0 0 {-g}" cone="elliptic" integrator="implicitfast"/>
  <default><geom condim="3" solref="0.0005 1" solimp="0.99 0.999 0.0001"/></default>
  <worldbody>
    <body name="palm">
      <joint name="palm_x" type="slide" axis="1 0 0"/>
      <joint name="palm_z" type="slide" axis="0 0 1"/>
      <geom name="palm" type="box" size="2 0.1 0.01" pos="0 0 -0.01" mass="1000"
            friction="{mu} 0 0"/>
    </body>
    <body name="block" pos="{l / 2} 0 {w / 2}">
      <joint name="block_x" type="slide" axis="1 0 0"/>
      <joint name="block_z" type="slide" axis="0 0 1"/>
      <joint name="block_angle" type="hinge" axis="0 -1 0"/>
      <geom name="block" type="box" size="{l / 2} 0.02 {w / 2}" mass="{m}" friction="{mu} 0 0"/>
    </body>
  </worldbody>
</mujoco>"""
    return mujoco.MjModel.from_xml_string(xml)


def run(model, values, palm_state, command=None, period=1e-3, horizon=1.0):
    """Steps MuJoCo. `palm_state(t)` gives the palm's (x, z, vx, vz) open loop; with `command`
    (t, θ, θ̇) -> (ax, az) the palm instead integrates the held command of each period."""
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    jx, jz, ja = (model.joint(n).qposadr[0] for n in ("block_x", "block_z", "block_angle"))
    vx, vz, va = (model.joint(n).dofadr[0] for n in ("block_x", "block_z", "block_angle"))
    px, pz = (model.joint(n).qposadr[0] for n in ("palm_x", "palm_z"))
    dx, dz = (model.joint(n).dofadr[0] for n in ("palm_x", "palm_z"))
    palm_geom, block_geom = model.geom("palm").id, model.geom("block").id
    l, w = values["block"]["length"], values["block"]["width"]
    goal = values["goal"]
    h = model.opt.timestep
    steps_per_period = max(1, round(period / h))
    p = np.zeros(2)
    v = np.zeros(2)
    accel = np.zeros(2)
    out = {"t": [], "theta": [], "normal_force_n": [], "slip_m": []}
    lifted = False
    reached = False
    f6 = np.zeros(6)
    step = 0
    while step * h < horizon:
        t = step * h
        theta, theta_dot = data.qpos[ja], data.qvel[va]
        if step % steps_per_period == 0:
            if theta >= goal["theta_min"] and goal["theta_dot"][0] <= theta_dot <= goal["theta_dot"][1]:
                reached = True
                break
            if command is not None:
                a = command(t, theta, theta_dot)
                if a is not None:
                    accel = np.array(a)
        if command is None:
            p[0], p[1], v[0], v[1] = palm_state(t)
        else:
            p = p + h * v + 0.5 * h * h * accel
            v = v + h * accel
        data.qpos[px], data.qpos[pz] = p
        data.qvel[dx], data.qvel[dz] = v
        mujoco.mj_step(model, data)
        step += 1
        normal = 0.0
        for i in range(data.ncon):
            c = data.contact[i]
            if {c.geom1, c.geom2} == {palm_geom, block_geom}:
                mujoco.mj_contactForce(model, data, i, f6)
                normal += f6[0]
        # The tipping corner (lower left in the body frame) against the palm point under it.
        a = data.qpos[ja]
        corner_x = data.qpos[jx] + l / 2 - (l / 2) * math.cos(a) + (w / 2) * math.sin(a)
        if a > 0.01 and normal <= 0.0:
            lifted = True
        if step % 10 == 0:
            out["t"].append(step * h)
            out["theta"].append(float(a))
            out["normal_force_n"].append(normal)
            out["slip_m"].append(float(corner_x - p[0]))
        if lifted or not (-0.2 < a < math.pi):
            break
    slip = np.abs(np.array(out["slip_m"]) - (out["slip_m"][0] if out["slip_m"] else 0.0))
    return {
        "reached_goal": reached,
        "lifted_off": lifted,
        "time_s": step * h,
        "max_slip_m": float(slip.max()) if slip.size else 0.0,
        "final_theta": float(data.qpos[ja]),
        "trace": out,
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument(
        "--duration",
        type=float,
        default=0.4,
        help="plan duration, s (0: the time-optimal plan with the recommended margins)",
    )
    ap.add_argument("--member", type=int, default=0, help="family member, from 0")
    ap.add_argument("--out", default="out/mujoco")
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    sc = phasedp.Scenario()
    tracker = phasedp.tracker(sc, duration=args.duration or None, member=args.member)
    duration = float(tracker.plan["t"][-1])
    values = tracker.scenario
    model = build_model(values)
    palm = tracker.palm
    keep = np.concatenate([[True], np.diff(palm["t"]) > 0])  # knots repeat at the switch
    t_palm = palm["t"][keep]
    palm = {k: palm[k][keep] for k in ("palm_x", "palm_y")}
    vx = np.gradient(palm["palm_x"], t_palm)
    vy = np.gradient(palm["palm_y"], t_palm)

    def along_plan(t):
        t = min(t, t_palm[-1])
        return (
            np.interp(t, t_palm, palm["palm_x"]),
            np.interp(t, t_palm, palm["palm_y"]),
            np.interp(t, t_palm, vx),
            np.interp(t, t_palm, vy),
        )

    horizon = 2.0 * duration + 0.5
    open_loop = run(model, values, along_plan, horizon=horizon)
    closed_loop = run(
        model, values, None, command=tracker.command, period=tracker.period, horizon=horizon
    )
    summary = {
        "duration_s": duration,
        "member": args.member,
        "margins": values["margin"],
        "open_loop": {k: v for k, v in open_loop.items() if k != "trace"},
        "closed_loop": {k: v for k, v in closed_loop.items() if k != "trace"},
        "min_normal_force_closed_loop_n": min(closed_loop["trace"]["normal_force_n"][5:] or [0.0]),
    }
    (out / "mujoco.json").write_text(json.dumps(summary, indent=2))
    print(json.dumps(summary, indent=2))

    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(9, 7), sharex=True)
        ax1.plot(tracker.plan["t"], tracker.plan["theta"], "k--", label="planned θ(t)")
        for name, r in (("open loop", open_loop), ("closed loop (phasedp.tracker)", closed_loop)):
            ax1.plot(r["trace"]["t"], r["trace"]["theta"], label=f"MuJoCo, {name}")
            ax2.plot(r["trace"]["t"], r["trace"]["normal_force_n"], label=f"MuJoCo, {name}")
        ax1.axhline(values["goal"]["theta_min"], color="grey", lw=0.8, label="goal θ_min")
        ax1.set_ylabel("block angle θ (rad)")
        ax1.legend()
        ax1.set_title(f"a {duration:.4g} s plan in MuJoCo: open loop and closed loop")
        ax2.axhline(0.0, color="red", lw=0.8)
        # The scale of the closed loop's force: the impact when the block lands on its short
        # side (tens of N, open loop past the goal) would flatten the rest.
        top = 1.5 * max(closed_loop["trace"]["normal_force_n"] or [1.0])
        ax2.set_ylim(-0.1 * top, top)
        ax2.set_ylabel("normal force (N; impacts off scale)")
        ax2.set_xlabel("time t (s)")
        ax2.legend()
        fig.tight_layout()
        fig.savefig(out / "mujoco.png", dpi=100)
    except ImportError:
        print("matplotlib is not installed: no figure", file=sys.stderr)

    ok = closed_loop["reached_goal"] and not closed_loop["lifted_off"]
    sys.exit(0 if ok else 1)


if __name__ == "__main__":
    main()

"""A plan executed in MuJoCo: the palm and the block built from a phasedp scenario, the palm
driven open loop along a family member's palm motion, then under phasedp's feedback law
(`phasedp.tracker`, the law of `phasedp execute`) through MuJoCo's own stepping, each with the
J̇·v term put back into MuJoCo's contact rows and in stock MuJoCo.

    pip install ./python mujoco matplotlib
    python python/examples/mujoco_execute.py --duration 0.4 --out out/mujoco

Writes mujoco.png (θ(t) planned and the four runs; the normal force) and mujoco.json, and exits 1
unless the closed-loop run with the J̇·v term stands the block up without lift-off (CI runs it so).

The model: the palm is a heavy box on two slide joints; every MuJoCo step its position and
velocity are set to the commanded ones and an applied force gives it the commanded acceleration
(its weight held up), so that the contact solve sees the palm accelerate as it does (open loop
along the member's palm motion, closed loop the palm acceleration the tracker holds for each
1 ms period). The block is a box on x, z slide joints and a hinge about −y (so its angle is
phasedp's θ, counter-clockwise), tipping about its lower left edge. Contacts are stiff (solref
5e-4 s, elliptic cones, μ from the scenario, 0.1 ms steps).

What stock MuJoCo needs, and what it does at zero margin: its contact solve asks the contact rows
for an acceleration `J q̈` and leaves out `J̇ q̇`, here the pivot's centripetal acceleration
`−θ̇² (p − c)` (about 10 m/s² near the top speed), so the corner it solves for creeps up off the
palm and the contact opens. `add_jdot_v` subtracts that term from each contact row's reference
acceleration between `mj_step1` and `mj_step2`. Measured (MuJoCo 4.1 from PyPI, member 0, the
recommended margins, 2 cores):
- the 0.4 s plan: with the term, closed loop stands the block up in 0.400 s, least normal force
  0.75 N, the pivot's travel 0.2 mm (MuJoCo's soft contact creeps); open loop also reaches the
  goal (0.429 s, having slid 23 mm: without feedback it drifts off the plan). Stock, both lift
  off at 0.16 s.
- the time-optimal plan (`--duration 0`, 0.2539 s): with the term, closed loop in 0.256 s, least
  normal force 0.17 N, travel 0.3 mm; stock, both lift off at 0.08 s.
- the zero-margin optimum played open loop: stock lifts off at 0.15 s (the issue's 0.155 s); with
  the term it rolls to the goal, least normal force 0.29 N, but slides 18 mm on the friction edge
  it rides: the limit has no slack for MuJoCo's contact model either.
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


def add_jdot_v(model, data, block, palm_geom, block_geom, hinge_dof):
    """Puts the J̇·v term back into the contact rows' reference accelerations (after
    `mj_step1`, before `mj_step2`): MuJoCo's constraint acceleration is `J qacc`, without the
    `J̇ qvel` of a contact point that moves on a rotating body. The palm only translates (its
    Jacobian and the contact frame are constant), so for a contact point p on the block the term
    is the point's centripetal acceleration `−ω² (p − c)` (c the block's centre, ω its hinge
    rate), projected on the contact frame's rows, with the sign of the block's side of the pair
    (MuJoCo's rows measure geom2 relative to geom1)."""
    omega = data.qvel[hinge_dof]
    centre = data.xpos[block]
    for i in range(data.ncon):
        c = data.contact[i]
        if {c.geom1, c.geom2} != {palm_geom, block_geom} or c.efc_address < 0:
            continue
        r = c.pos - centre
        r[1] = 0.0  # the hinge's axis is y: the rotation is in the x–z plane
        accel = -omega * omega * r
        side = 1.0 if c.geom2 == block_geom else -1.0
        frame = c.frame.reshape(3, 3)
        for k in range(c.dim):
            data.efc_aref[c.efc_address + k] -= side * frame[k] @ accel


def run(model, values, palm_state, command=None, period=1e-3, horizon=1.0, jdot=True):
    """Steps MuJoCo. `palm_state(t)` gives the palm's (x, z, vx, vz, ax, az) open loop; with
    `command` (t, θ, θ̇) -> (ax, az) the palm instead integrates the held command of each period.
    Each step the palm's position and velocity are set to the commanded ones and a force gives it
    the commanded acceleration (its weight held up), so that the contact solve sees the palm
    accelerate as it does. With `jdot` (the default), the contact rows get the J̇·v term back
    ([`add_jdot_v`]); without it, stock MuJoCo."""
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    jx, jz, ja = (model.joint(n).qposadr[0] for n in ("block_x", "block_z", "block_angle"))
    vx, vz, va = (model.joint(n).dofadr[0] for n in ("block_x", "block_z", "block_angle"))
    px, pz = (model.joint(n).qposadr[0] for n in ("palm_x", "palm_z"))
    dx, dz = (model.joint(n).dofadr[0] for n in ("palm_x", "palm_z"))
    palm_geom, block_geom = model.geom("palm").id, model.geom("block").id
    block = model.body("block").id
    palm_mass = model.body("palm").mass[0]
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
            p[0], p[1], v[0], v[1], accel[0], accel[1] = palm_state(t)
        else:
            p = p + h * v + 0.5 * h * h * accel
            v = v + h * accel
        data.qpos[px], data.qpos[pz] = p
        data.qvel[dx], data.qvel[dz] = v
        data.qfrc_applied[dx] = palm_mass * accel[0]
        data.qfrc_applied[dz] = palm_mass * (accel[1] + values["world"]["gravity"])
        if jdot:
            mujoco.mj_step1(model, data)
            add_jdot_v(model, data, block, palm_geom, block_geom, va)
            mujoco.mj_step2(model, data)
        else:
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
    keys = ("palm_x", "palm_y", "palm_vx", "palm_vy", "palm_ax", "palm_ay")
    t_palm = palm["t"]

    def along_plan(t):
        # Knots repeat at a switch (the acceleration jumps): interpolation takes the later one.
        t = min(t, t_palm[-1])
        k = max(1, min(len(t_palm) - 1, int(np.searchsorted(t_palm, t, side="right"))))
        t0, t1 = t_palm[k - 1], t_palm[k]
        f = 0.0 if t1 <= t0 else (t - t0) / (t1 - t0)
        return tuple(palm[key][k - 1] + f * (palm[key][k] - palm[key][k - 1]) for key in keys)

    horizon = 2.0 * duration + 0.5
    runs = {}
    for jdot in (True, False):
        name = "with J̇·v" if jdot else "stock"
        runs[f"open loop, {name}"] = run(model, values, along_plan, horizon=horizon, jdot=jdot)
        runs[f"closed loop, {name}"] = run(
            model,
            values,
            None,
            command=tracker.command,
            period=tracker.period,
            horizon=horizon,
            jdot=jdot,
        )
    closed_loop = runs["closed loop, with J̇·v"]
    summary = {
        "duration_s": duration,
        "member": args.member,
        "margins": values["margin"],
        **{
            name: {
                **{k: v for k, v in r.items() if k != "trace"},
                "min_normal_force_n": min(r["trace"]["normal_force_n"][5:] or [0.0]),
            }
            for name, r in runs.items()
        },
    }
    (out / "mujoco.json").write_text(json.dumps(summary, indent=2))
    print(json.dumps(summary, indent=2))

    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(9, 7), sharex=True)
        ax1.plot(tracker.plan["t"], tracker.plan["theta"], "k--", label="planned θ(t)")
        styles = {
            "open loop, with J̇·v": ("tab:blue", "-"),
            "closed loop, with J̇·v": ("tab:green", "-"),
            "open loop, stock": ("tab:blue", ":"),
            "closed loop, stock": ("tab:green", ":"),
        }
        for name, r in runs.items():
            colour, line = styles[name]
            label = f"MuJoCo, {name}" + (" (phasedp.tracker)" if "closed" in name else "")
            ended = " — lifts off" if r["lifted_off"] else ""
            ax1.plot(r["trace"]["t"], r["trace"]["theta"], color=colour, ls=line, label=label + ended)
            if r["lifted_off"] and r["trace"]["t"]:
                ax1.plot(r["trace"]["t"][-1], r["trace"]["theta"][-1], "x", color=colour, ms=10)
            ax2.plot(r["trace"]["t"], r["trace"]["normal_force_n"], color=colour, ls=line, label=label)
        ax1.axhline(values["goal"]["theta_min"], color="grey", lw=0.8, label="goal θ_min")
        ax1.set_ylabel("block angle θ (rad)")
        ax1.legend()
        ax1.set_title(
            f"a {duration:.4g} s plan in MuJoCo: open and closed loop, with the J̇·v term and stock"
        )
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

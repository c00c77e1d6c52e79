"""How fast a policy drives its joints against their motors' velocity limits, per physics step.

    python scripts/joint_speed.py POLICY_DIR [--speed 0.5] [--worlds 8] [--seconds 10]

Runs the evaluation sim (`dbhl eval`'s) on planar ground at a heading command and prints, for the
joints that come closest to their limit, the peak |dq| / limit, how many worlds pass twice the
limit (the deploy controller's bound), for how many consecutive physics steps at most, and the
share of physics steps beyond the limit itself. The simulated motors limit the torque only, so a
policy can drive a joint faster than the real motor turns; this measures by how much.
"""

from __future__ import annotations

import argparse

import numpy as np

from dbhl.eval.evaluate import setting_terrain
from dbhl.eval.rollout import SimToSim
from dbhl.eval.settings import EvalConfig, sim_settings
from dbhl.robot.figures import load_figures
from dbhl.runtime.policy import OnnxPolicy


def longest_run(over: np.ndarray) -> int:
    """Longest run of True along axis 0 of `over` (T, N), over every column."""
    best = cur = np.zeros(over.shape[1], dtype=int)
    for row in over:
        cur = np.where(row, cur + 1, 0)
        best = np.maximum(best, cur)
    return int(best.max()) if best.size else 0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("policy")
    ap.add_argument("--speed", type=float, default=0.5)
    ap.add_argument("--worlds", type=int, default=8)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--start-noise", type=float, default=0.05)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--top", type=int, default=6)
    a = ap.parse_args()
    policy = OnnxPolicy(a.policy)
    s = sim_settings("eval", policy.contract, duration_s=a.seconds, speed=a.speed)
    runner = SimToSim(policy, setting_terrain("planar", 1.0, EvalConfig()), a.worlds,
                      timestep=s.timestep, substeps=s.substeps)
    m = runner.model
    figs = load_figures(policy.contract.get("robot", "h1_2"))
    names = [m.joint(i).name for i in range(1, m.njnt)]  # joint 0: the floating base
    limit = np.array([figs.joint(j).velocity_limit for j in names])
    ratios: list[np.ndarray] = []
    step = runner.sim.step

    def one_at_a_time(n: int):  # every physics step's velocities, not only the control step's
        out = None
        for _ in range(n):
            out = step(1)
            ratios.append(np.abs(runner.sim.qvel.numpy()[:, 6:]) / limit)
        return out

    runner.sim.step = one_at_a_time
    out = runner.run(s.duration_s, a.speed, start_noise=a.start_noise,
                     rng=np.random.default_rng(a.seed))
    r = np.array(ratios)  # (physics steps, worlds, joints)
    print(f"{a.worlds} worlds, {s.duration_s:g} s at {a.speed:g} m/s, physics step "
          f"{s.timestep * 1000:g} ms, {int(out.fell.sum())} fell")
    print("| joint | limit (rad/s) | peak / limit | worlds past 2x | longest past 2x (steps) "
          "| steps past 1x |")
    print("|---|---:|---:|---:|---:|---:|")
    for j in np.argsort(-r.max((0, 1)))[:a.top]:
        over2 = r[:, :, j] > 2.0
        print(f"| {names[j]} | {limit[j]:g} | {r[:, :, j].max():.2f} | "
              f"{int(over2.any(0).sum())}/{a.worlds} | {longest_run(over2)} | "
              f"{100 * float((r[:, :, j] > 1.0).mean()):.1f} % |")


if __name__ == "__main__":
    main()

"""Sim-to-sim evaluation: the metrics on known cases, a scripted robot, a scripted fall, the
robot's latency and start noise at the physics-step level, the outputs, bad input."""

from __future__ import annotations

import copy
import json
import shutil
from pathlib import Path

import mujoco
import numpy as np
import pytest
import torch
from conftest import feet_collide

import dbhl
from dbhl.cli.main import main
from dbhl.errors import DbhlError
from dbhl.eval.evaluate import evaluate, setting_terrain, write_outputs
from dbhl.eval.kicks import kick_sweep, lip_ceiling
from dbhl.eval.metrics import leg_gap_summary, rear_foot_displacement, summarize
from dbhl.eval.push_falls import push_falls
from dbhl.eval.rollout import LegGap, Push, SimToSim, random_pushes, single_push
from dbhl.eval.settings import EvalConfig, latency_steps, sim_settings
from dbhl.robot.build import LEG_GAP_CUTOFF, LEG_GAP_PREFIX, SOLE_SITES
from dbhl.runtime.policy import OnnxPolicy

SHIPPED = Path(dbhl.__file__).resolve().parent / "assets" / "policies" / "dbhl-cpu"


def test_metrics_on_synthetic_trajectories():
    m = summarize(np.array([0.0, 4.0, 5.0, 3.99]))
    assert m["success_rate"] == 0.5 and m["success_std"] == 0.5
    assert m["mxd"] == pytest.approx(3.2475) and m["episodes"] == 4
    assert m["mxd_std"] == pytest.approx(np.std([0.0, 4.0, 5.0, 3.99]))
    still = summarize(np.zeros(100))
    assert still == {"success_rate": 0.0, "success_std": 0.0, "mxd": 0.0, "mxd_std": 0.0,
                     "episodes": 100}
    with pytest.raises(DbhlError):
        summarize(np.array([np.nan]))


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """Two exported policies of one tiny untrained actor, real ONNX + contract through the real
    path: `raw` (small actions that change with the observation) and `policy`, whose actions
    are exactly 0 (PD at the default pose: the actor's last layer zeroed before export)."""
    import torch

    from dbhl.learner.run import TrainingRun, TrainSettings

    root = tmp_path_factory.mktemp("zero")
    run = TrainingRun.start(TrainSettings(num_envs=2, max_iterations=1,
                                          env_overrides={"track": "flat_0.35"},
                                          learner_overrides={"actor.hidden_dims": "16",
                                                             "critic.hidden_dims": "16"}),
                            root / "run")
    run.export(root / "raw")
    last = run.runner.alg.actor.mlp[-1]
    with torch.no_grad():
        last.weight.zero_()
        last.bias.zero_()
    run.export(root / "policy")
    return root


@pytest.fixture(scope="module")
def zero_policy(exported):
    return exported / "policy"


@pytest.fixture(scope="module")
def raw_policy(exported):
    return exported / "raw"


def test_a_robot_that_stands_still_has_zero_displacement_and_no_success(zero_policy):
    policy = OnnxPolicy(zero_policy)
    sim = sim_settings("eval", policy.contract)
    runner = SimToSim(policy, setting_terrain("flat", 0.35, EvalConfig()), 4,
                      timestep=sim.timestep, substeps=sim.substeps)
    out = runner.run(0.6, speed=0.0)  # the PD holds the default pose for well over 0.6 s
    assert not out.fell.any()
    assert np.abs(out.x_displacement).max() < 0.05  # it starts to tip, slowly
    assert summarize(out.x_displacement)["success_rate"] == 0.0
    # without a walking policy the robot falls within a few seconds: a fall is detected and
    # its x-displacement frozen at the rear foot's x of the step before the fall
    out = runner.run(6.0, speed=0.3, record=True)
    assert out.fell.all() and (out.fall_time < 6.0).all()
    for i in range(4):
        fall = int(np.flatnonzero(out.fallen[:, i])[0])  # the row of the fall (0 = the start)
        assert out.fall_time[i] == pytest.approx(fall * policy.control_dt)
        assert out.tilt[fall, i] > 1.0 or out.height[fall, i] < 0.4  # what detected it
        assert out.x_displacement[i] == out.rear_x[fall - 1, i] - out.rear_x[0, i]
        assert abs(out.x_displacement[i]) < abs(out.x_at_fall[i])  # the topple is not counted
    assert np.abs(out.x_displacement).max() < 0.5  # it never walked
    later = runner.run(9.0, speed=0.3)  # frozen: more time changes nothing
    np.testing.assert_array_equal(later.x_displacement, out.x_displacement)


@pytest.mark.parametrize("on", [False, True])
def test_leg_collision_reaches_the_eval_model(zero_policy, on):
    policy = OnnxPolicy(zero_policy)
    sim = sim_settings("eval", policy.contract)
    m = SimToSim(policy, setting_terrain("flat", 0.35, EvalConfig()), 1, timestep=sim.timestep,
                 substeps=sim.substeps, leg_collision=on).model
    assert feet_collide(m) == on


def test_stance_is_the_soles_sideways_distance_in_the_heading_frame(zero_policy):
    """At the home pose turned to three headings, the stance is the soles' y distance that
    MuJoCo's own sites give at heading 0: the turn is taken out, the sign is left minus right."""
    policy = OnnxPolicy(zero_policy)
    sim = sim_settings("eval", policy.contract)
    r = SimToSim(policy, setting_terrain("planar", 1.0, EvalConfig()), 3,
                 timestep=sim.timestep, substeps=sim.substeps)
    qpos = np.repeat(r.qpos0[None], 3, 0)
    for i, yaw in enumerate((0.0, np.pi / 2, -3 * np.pi / 4)):
        qpos[i, 3:7] = [np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]
    r.sim.reset(torch.arange(3), torch.as_tensor(qpos), torch.zeros(3, r.model.nv))
    r.sim.forward()
    d = mujoco.MjData(r.model)
    d.qpos[:] = r.qpos0
    mujoco.mj_kinematics(r.model, d)
    width = d.site(SOLE_SITES["left"]).xpos[1] - d.site(SOLE_SITES["right"]).xpos[1]
    assert 0.1 < width < 0.4
    assert abs(r._feet("sole_pos")[1, 0, 1] - r._feet("sole_pos")[1, 1, 1]) < 1e-6  # turned
    np.testing.assert_allclose(r._stance(), width, atol=1e-6)


def _spy_on_leg_collision(monkeypatch, module: str) -> list[bool]:
    """Patch `module`'s SimToSim to record, per runner built, whether its feet can collide."""
    seen = []

    class Spy(SimToSim):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            seen.append(feet_collide(self.model))

    monkeypatch.setattr(f"{module}.SimToSim", Spy)
    return seen


@pytest.mark.parametrize("legs", [[], ["--leg-collision"]])
def test_dbhl_eval_push_test_writes_its_trace(zero_policy, tmp_path, capsys, monkeypatch, legs):
    seen = _spy_on_leg_collision(monkeypatch, "dbhl.eval.evaluate")
    assert main(["eval", str(zero_policy), "--push-test", "--no-snapshots", "--out",
                 str(tmp_path), *legs]) == 0
    assert seen == [bool(legs)]
    data = json.loads((tmp_path / "push.json").read_text())
    assert data["leg_collision"] == bool(legs) and data["width"] == 0.30
    (trace,) = data["traces"].values()
    assert len(trace["t"]) == len(trace["zmp_distance"]) > 0
    assert trace["zmp_distance"][0] is not None  # upright at first
    # the held pose is pushed off the path and falls, and the line says when
    assert trace["fell"] and f"fell at {trace['fall_time']:.2f} s" in capsys.readouterr().out
    assert (tmp_path / "push_zmp.png").stat().st_size > 1000


@pytest.mark.parametrize("legs", [[], ["--leg-collision"]])
def test_dbhl_eval_speed_map_takes_leg_collision(zero_policy, tmp_path, monkeypatch, legs):
    seen = _spy_on_leg_collision(monkeypatch, "dbhl.eval.tracking")
    assert main(["eval", str(zero_policy), "--speed-map", "0.3", "--episodes", "1",
                 "--duration", "6", "--out", str(tmp_path), *legs]) == 0
    assert seen == [bool(legs)]
    assert json.loads((tmp_path / "speed_map.json").read_text())["leg_collision"] == bool(legs)


def test_a_push_moves_the_robot_sideways(zero_policy):
    policy = OnnxPolicy(zero_policy)
    sim = sim_settings("eval", policy.contract)
    runner = SimToSim(policy, setting_terrain("flat", 1.0, EvalConfig()), 2,
                      timestep=sim.timestep, substeps=sim.substeps)
    calm = runner.run(0.3, 0.0, record=True)
    pushed = runner.run(0.3, 0.0, push=single_push(2, 0.1, 0.6), record=True)
    assert np.abs(calm.lateral[-1]).max() < 0.01
    assert pushed.lateral[-1].min() > 0.03  # 0.6 m/s for ~0.2 s, slowed by the feet
    assert np.isfinite(calm.zmp_distance).all()  # standing: the ZMP is defined throughout
    pushes = random_pushes(50, 25.0, 0.6, 6.0, np.random.default_rng(0))
    n = np.isfinite(pushes.times).sum(0)
    assert 1.5 < n.mean() < 7.0 and np.abs(pushes.delta_v).max() <= 0.6


def test_x_displacement_is_the_rear_foot_before_the_fall():
    # 2 episodes of 6 steps, the rear foot 0.1 m further each step; episode 0's fall is
    # detected at step 5 (its pelvis may have swung anywhere: it is not read), episode 1 never
    # falls; a non-finite reading keeps the last value
    x = np.array([[0.0, 0.0], [0.1, 0.1], [0.2, 0.2], [0.3, 0.3], [0.4, 0.4], [0.9, 0.5],
                  [0.9, np.nan]])
    fallen = np.zeros((7, 2), dtype=bool)
    fallen[5:, 0] = True
    np.testing.assert_allclose(rear_foot_displacement(x, fallen), [0.4, 0.5])
    np.testing.assert_allclose(rear_foot_displacement(x[:6]), [0.9, 0.5])  # no fall at all
    # a start offset is subtracted
    np.testing.assert_allclose(rear_foot_displacement(x + 2.0, fallen), [0.4, 0.5])
    with pytest.raises(DbhlError, match="one shape"):
        rear_foot_displacement(x, fallen[:3])


def test_a_forward_fall_counts_the_feet_not_the_topple(zero_policy):
    """A scripted forward fall: the PD holds the default pose (zero actions) and the pelvis is
    kicked forward at 1 m/s. The pelvis swings ~0.9 m forward by the time the fall is detected
    (tilt 1 rad); the feet never step, so the x-displacement must stay near 0."""
    policy = OnnxPolicy(zero_policy)
    sim = sim_settings("eval", policy.contract)
    runner = SimToSim(policy, setting_terrain("flat", 1.0, EvalConfig()), 2,
                      timestep=sim.timestep, substeps=sim.substeps)
    kick = Push(np.full((1, 2), 0.1), np.tile([1.0, 0.0], (1, 2, 1)))
    out = runner.run(4.0, 0.0, push=kick, record=True)
    assert out.fell.all()
    assert (np.abs(out.x_displacement) < 0.35).all(), out.x_displacement  # not the swing
    assert (out.x_at_fall > 0.7).all()  # the pelvis x when the fall was detected
    np.testing.assert_array_equal(  # the rule of dbhl.eval.metrics, on the recorded traces
        out.x_displacement, rear_foot_displacement(out.rear_x, out.fallen))
    # the tilt is MuJoCo's: the angle of the pelvis body's z axis from the vertical (xmat)
    pelvis = runner.model.body("pelvis").id
    xmat = runner.sim.data_field("xmat").numpy()[:, pelvis].reshape(-1, 3, 3)
    np.testing.assert_allclose(out.tilt[-1], np.arccos(xmat[:, 2, 2]), atol=1e-9)
    # both are down at the last step, and by the tilt alone: past 1 rad there and not the step
    # before, the pelvis still well up, the soles on the path
    assert (out.fall_time == out.fall_time[0]).all()
    assert (out.tilt[-1] > 1.0).all() and (out.tilt[-2] < 1.0).all()
    assert out.fall_cause_counts() == {"tilt": 2, "low": 0, "foot_off": 0, "unstable": 0}
    xpos = runner.sim.data_field("xpos").numpy()[:, pelvis]
    np.testing.assert_allclose(out.forward[-1], xpos[:, 0], atol=1e-9)
    # the rear foot is the smaller x of MuJoCo's two sole sites
    sites = [runner.model.site(f"{side}_sole").id for side in ("left", "right")]
    site_x = runner.sim.data_field("site_xpos").numpy()[:, sites, 0]
    np.testing.assert_allclose(out.rear_x[-1], site_x.min(axis=1), atol=1e-9)
    # a fall the old way (x at the detection) would have counted
    assert summarize(out.x_displacement)["mxd"] < summarize(out.x_at_fall)["mxd"] - 0.4


def test_each_fall_is_put_down_to_the_push_before_it():
    # world 0: kicked 0.5 m/s sideways at 1 s, down at 1.6 s; world 1: kicked at 1 s and 5 s,
    # down 4 s after the second (past the window); world 2: kicked at 2 s, again at 2.5 s, down
    # at 3.0 s (the second push's), a third push at 4 s after the fall; world 3 never falls
    inf = np.inf
    times = np.array([[1.0, 1.0, 2.5, 3.0], [inf, 5.0, 2.0, inf], [inf, inf, 4.0, inf]])
    dv = np.zeros((3, 4, 2))
    dv[0, :, 1] = [0.5, 0.1, 0.4, -0.2]
    dv[1, 1, 1], dv[1, 2, 1], dv[2, 2, 1] = -0.35, 0.2, 0.55
    dv[0, 2, 0] = 0.5
    out = push_falls(Push(times, dv), np.array([1.6, 9.0, 3.0, inf]), 0.6)
    assert out["falls"] == 3 and out["falls_after_a_push"] == 2 and out["pushes"] == 6
    assert out["median_s_to_fall"] == pytest.approx(0.55)  # 0.6 and 0.5 s
    lateral = [(b["from"], b["to"], b["pushes"], b["falls_after"]) for b in out["by_lateral"]]
    assert lateral == [(0.0, 0.15, 1, 0), (0.15, 0.3, 2, 0), (0.3, 0.45, 2, 1),
                       (0.45, 0.6, 1, 1)]
    forward = [(b["pushes"], b["falls_after"]) for b in out["by_forward"]]
    assert forward == [(0, 0), (0, 0), (5, 1), (1, 1)]  # -0.6..-0.3, .., 0.3..0.6
    assert "by_offset" not in out  # the kicks as drawn carry no offsets
    # where each kick landed (|y| m off the centreline); world 2's third, after its fall, and
    # the NaNs of kicks that never landed are not counted
    offset = np.array([[0.02, -0.05, 0.08, 0.0], [np.nan, 0.12, 0.07, np.nan],
                       [np.nan, np.nan, 0.15, np.nan]])
    out = push_falls(Push(times, dv, offset), np.array([1.6, 9.0, 3.0, inf]), 0.6)
    rows = [(b["from"], b["to"], b["strong"]["pushes"], b["strong"]["falls_after"],
             b["weak"]["pushes"], b["weak"]["falls_after"]) for b in out["by_offset"]]
    assert rows == [(0.0, 0.03, 1, 1, 1, 0), (0.03, 0.06, 0, 0, 1, 0), (0.06, 0.1, 1, 1, 1, 0),
                    (0.1, None, 1, 0, 0, 0)]
    # the strong kicks toward the side the robot already stood off to: worlds 0 and 2, not 1's
    assert out["strong_toward_offset"] == {"pushes": 2, "falls_after": 2}
    with pytest.raises(DbhlError, match="do not match"):
        push_falls(Push(times, dv), np.zeros(3), 0.6)


def test_a_kick_too_hard_for_a_narrow_path_is_the_push_its_fall_follows(zero_policy):
    """The PD holding the default pose on the 0.25 m path (it topples by itself after ~1.6 s):
    kicked sideways at 1.2 m/s it is down within 0.8 s, kicked at 0.05 m/s it still stands
    at 1.2 s; only the first fall is put down to its kick."""
    policy = OnnxPolicy(zero_policy)
    sim = sim_settings("eval", policy.contract)
    runner = SimToSim(policy, setting_terrain("flat", 0.25, EvalConfig()), 2,
                      timestep=sim.timestep, substeps=sim.substeps)
    dt = policy.control_dt
    # drawn between two control steps, the kicks land at the next one; world 0's second, drawn
    # after the episode's end, never does; world 1's second lands where the first left it
    kick = Push(np.array([[0.1 + 0.3 * dt] * 2, [5.0, 0.6 + 0.3 * dt]]),
                np.array([[[0.0, 1.2], [0.0, 0.05]], [[0.0, 0.5], [0.0, 0.05]]]))
    out = runner.run(1.2, 0.0, push=kick, record=True)
    assert out.fell.tolist() == [True, False]
    landed = np.ceil(0.1 / dt + 0.3) * dt
    second = np.ceil(0.6 / dt + 0.3) * dt
    np.testing.assert_allclose(out.pushes.times, [[landed] * 2, [np.inf, second]])
    np.testing.assert_array_equal(out.pushes.delta_v, kick.delta_v)
    # the offset is the pelvis y at the start of the landing step: the trace one step before
    k = int(round(second / dt))
    assert out.times[k - 1] == pytest.approx(second)
    assert out.pushes.offset[1, 1] == pytest.approx(out.lateral[k - 1, 1], abs=1e-12)
    assert out.pushes.offset[1, 1] > 0.005  # moved by the first kick
    assert np.isnan(out.pushes.offset[1, 0]) and abs(out.pushes.offset[0]).max() < 1e-3
    res = push_falls(out.pushes, out.fall_time, 1.2)
    assert res["falls_after_a_push"] == 1 and res["pushes"] == 3
    assert [b["falls_after"] for b in res["by_lateral"]] == [0, 0, 0, 1]
    assert 0.1 < res["median_s_to_fall"] < 1.1
    centred = res["by_offset"][0]  # the first kicks land on the centreline
    assert centred["strong"] == {"pushes": 1, "falls_after": 1}
    assert centred["weak"]["pushes"] + res["by_offset"][1]["weak"]["pushes"] == 2


def _record_physics(runner: SimToSim) -> dict[str, list]:
    """Step the runner's sim one physics step at a time and record, per physics step, the ctrl
    it held, the joint state before it and the actuator force MuJoCo applied in it; and per
    control step the PD targets the policy produced and the sizes of the step calls."""
    rec: dict[str, list] = {k: [] for k in ("ctrl", "q", "qd", "force", "targets", "calls")}
    sim, policy = runner.sim, runner.policy
    step, targets = sim.step, policy.targets

    def one_at_a_time(n=1):
        rec["calls"].append(n)
        for _ in range(n):
            rec["ctrl"].append(sim.ctrl.numpy().copy())
            rec["q"].append(sim.qpos.numpy()[:, 7:].copy())
            rec["qd"].append(sim.qvel.numpy()[:, 6:].copy())
            report = step(1)
            rec["force"].append(sim.data_field("actuator_force").numpy().copy())
        return report

    def recorded(actions):
        out = targets(actions)
        rec["targets"].append(out.copy())
        return out

    sim.step, policy.targets = one_at_a_time, recorded
    return rec


@pytest.mark.parametrize("latency_ms, steps", [(0.0, 0), (6.0, 3), (30.0, 15)])
def test_latency_applies_each_target_that_many_physics_steps_late(raw_policy, latency_ms,
                                                                  steps):
    policy = OnnxPolicy(raw_policy)
    sim = sim_settings("eval", policy.contract)  # dt 0.002 x 10
    runner = SimToSim(policy, setting_terrain("flat", 1.0, EvalConfig()), 2,
                      timestep=sim.timestep, substeps=sim.substeps, latency_ms=latency_ms)
    assert runner.latency_steps == steps and runner.latency_ms == pytest.approx(latency_ms)
    rec = _record_physics(runner)
    runner.run(0.2, 0.3)  # 10 control steps, 100 physics steps
    targets, ctrl = np.array(rec["targets"]), np.array(rec["ctrl"])
    assert len(targets) == 10 and len(ctrl) == 100
    assert np.abs(np.diff(targets, axis=0)).max() > 1e-3  # the targets do change
    # physics step j applies the target computed at control step (j - latency) // 10
    expect = np.array([targets[(j - steps) // 10] if j >= steps else
                       np.repeat(policy.default[None], 2, 0) for j in range(100)])
    np.testing.assert_array_equal(ctrl, expect)
    split = steps % 10
    assert rec["calls"] == ([split, 10 - split] if split else [10]) * 10
    # ... and MuJoCo's actuator force in that step is the PD law on exactly that target
    lo, hi = runner.model.actuator_forcerange.T
    q, qd, force = np.array(rec["q"]), np.array(rec["qd"]), np.array(rec["force"])

    def pd(target):
        return np.clip(policy.kp * (target - q) - policy.kd * qd, lo, hi)

    np.testing.assert_allclose(force, pd(expect), atol=1e-9)
    if steps:  # the undelayed targets would have been other forces
        undelayed = np.array([targets[j // 10] for j in range(100)])
        assert np.abs(force - pd(undelayed)).max() > 0.1


def test_latency_is_rounded_to_whole_physics_steps():
    assert latency_steps(0.0, 0.002) == 0 and latency_steps(100.0, 0.002) == 50
    assert latency_steps(1.0, 0.002) == 1 and latency_steps(0.9, 0.002) == 0  # halves up
    assert latency_steps(7.5, 0.005) == 2 and latency_steps(7.4, 0.005) == 1
    with pytest.raises(DbhlError, match="latency_ms=101"):
        latency_steps(101.0, 0.002)


def test_start_noise_perturbs_the_spawn_joint_angles_within_r(zero_policy):
    policy = OnnxPolicy(zero_policy)
    sim = sim_settings("eval", policy.contract)
    runner = SimToSim(policy, setting_terrain("flat", 1.0, EvalConfig()), 16,
                      timestep=sim.timestep, substeps=sim.substeps)
    rec = _record_physics(runner)
    out = runner.run(0.02, 0.0, start_noise=0.2, rng=np.random.default_rng(3))
    spawn, default = out.spawn_qpos, runner.qpos0
    np.testing.assert_array_equal(rec["q"][0], spawn[:, 7:])  # what the sim started from
    delta = spawn[:, 7:] - default[7:]
    assert np.abs(delta).max() <= 0.2 and np.abs(delta).max() > 0.15
    assert (delta != 0).mean() > 0.9  # (0 only where the default sits at a joint limit)
    m = runner.model
    lo, hi = m.jnt_range[1:, 0], m.jnt_range[1:, 1]  # joint 0 is the free joint
    assert ((spawn[:, 7:] >= lo - 1e-12) & (spawn[:, 7:] <= hi + 1e-12)).all()
    np.testing.assert_array_equal(spawn[:, 3:7], np.tile(default[3:7], (16, 1)))  # upright
    # the feet's lowest point where the default pose has it: MuJoCo's own collision test of the
    # foot boxes against the walkway, the deepest contact, is as in the default pose
    m = copy.copy(m)
    feet = {m.geom(f"{side}_foot").id for side in SOLE_SITES}
    m.geom_margin[list(feet)] = 0.01  # report contacts up to 1 cm apart, with their distance
    data = mujoco.MjData(m)

    def deepest(qpos):
        data.qpos[:] = qpos
        mujoco.mj_forward(m, data)
        contacts = data.contact[:data.ncon]
        return min((c.dist for c in contacts if {c.geom1, c.geom2} & feet), default=np.inf)

    standing = deepest(default)
    assert -0.005 < standing < 0.001  # the default pose stands on the walkway
    for qpos in spawn:
        assert deepest(qpos) == pytest.approx(standing, abs=1e-6)
    again = runner.run(0.02, 0.0, start_noise=0.2, rng=np.random.default_rng(3))
    np.testing.assert_array_equal(again.spawn_qpos, spawn)  # reproducible from the seed
    calm = runner.run(0.02, 0.0)
    np.testing.assert_array_equal(calm.spawn_qpos, np.tile(default, (16, 1)))  # default: none


def test_evaluate_writes_json_table_and_plot(zero_policy, tmp_path):
    cfg = EvalConfig(terrains=("flat", "stairs"), widths=(0.25, 0.35), episodes=3,
                     duration_s=1.0, sim="train", latency_ms=8.0, start_noise=0.1,
                     leg_collision=True, leg_gap=True)
    report = evaluate(zero_policy, cfg, progress=False)
    res = report["results"]
    # --sim train steps at the policy's dt 0.005: 8 ms is 1.6 steps, applied as 2 (10 ms)
    assert report["conditions"] == {"latency_ms": 10.0, "latency_steps": 2,
                                    "latency_ms_requested": 8.0, "start_noise": 0.1,
                                    "leg_collision": True, "leg_gap": True}
    assert set(res) == {"flat", "stairs"} and set(res["flat"]) == {"0.25", "0.35"}
    for by_width in res.values():
        for m in by_width.values():
            assert {"success_rate", "success_std", "mxd", "mxd_std", "episodes"} <= set(m)
            assert m["episodes"] == 3
    paths = write_outputs(report, tmp_path)
    assert json.loads(paths["json"].read_text())["results"] == json.loads(json.dumps(res))
    table = paths["table"].read_text()
    assert "| policy | success |" in table and "stairs 0.35" in table
    assert "latency 10 ms, start noise ±0.1 rad, legs colliding" in table
    falls = [f"{res[t][w]['falls']}/3" for t in ("flat", "stairs") for w in ("0.25", "0.35")]
    assert "| policy | falls | " + " | ".join(falls) + " |" in table
    # the pushed setting says which pushes its falls followed; stairs are not pushed
    for w in ("0.25", "0.35"):
        pf = res["flat"][w]["push_falls"]
        assert pf["falls"] == res["flat"][w]["falls"] >= pf["falls_after_a_push"]
        assert "push_falls" not in res["stairs"][w]
        cells = [f"{b['falls_after']}/{b['pushes']}" for key in ("by_lateral", "by_forward")
                 for b in pf[key]]  # the lateral bins, then the forward ones
        assert f"| flat {w} | {pf['falls_after_a_push']}/{pf['falls']} | " + \
            " | ".join(cells) + " |" in table
    assert "Falls after a push" in table and "| Δv_x -0.60–-0.30 |" in table
    # the legs' gap in every setting, over the upright steps of its 3 episodes
    for t, by_width in res.items():
        for w, m in by_width.items():
            gap = m["leg_gap"]
            assert 0 < gap["upright_steps"] <= 3 * 200 and 0 <= gap["overlap_step_share"] <= 1
            assert f"| {t} {w} | {gap['overlap_step_share']:.2f} | " in table
    assert "The legs' collision shapes overlapping" in table
    # every fall has a cause, each cause counts falls only
    for by_width in res.values():
        for m in by_width.values():
            causes = m["fall_causes"]
            assert set(causes) == {"tilt", "low", "foot_off", "unstable"}
            assert max(causes.values()) <= m["falls"] <= sum(causes.values())
    assert paths["plot"].stat().st_size > 1000


@pytest.mark.parametrize("argv, message", [
    (["eval", "/no/such/policy"], "does not exist"),
    (["eval", "{policy}", "--widths", "0.05"], "width=0.05 is out of range"),
    (["eval", "{policy}", "--terrains", "ice"], "unknown terrain 'ice'"),
    (["eval", "{policy}", "--track", "moon"], "unknown track 'moon'"),
    (["eval", "{policy}", "--latency-ms", "150"], "latency_ms=150.0 is out of range"),
    (["eval", "{policy}", "--latency-ms", "-2"], "latency_ms=-2.0 is out of range"),
    (["eval", "{policy}", "--start-noise", "0.6"], "start_noise=0.6 is out of range"),
    (["eval", "{policy}", "--out", "{file}/sub"], "/file' is not a directory"),
    (["eval", "{policy}", "--push-test", "--latency-ms", "20"], "not to --push-test"),
    (["eval", "{policy}", "--kick-sweep", "0"], "allowed: kicks in (0, 3] m/s"),
    (["eval", "{policy}", "--kick-sweep", "--track", "realworld"], "--track and --terrains"),
    (["eval", "{policy}", "--kick-sweep", "--widths", "3"], "width=3.0 is out of range"),
    (["eval", "{policy}", "--kick-sweep", "--latency-ms", "10"], "do not apply to --kick-sweep"),
    (["eval", "{policy}", "--kick-sweep", "--leg-gap"], "not to --speed-map, --kick-sweep"),
])
def test_bad_eval_input_is_one_line(argv, message, zero_policy, capsys, tmp_path,
                                    monkeypatch):
    (tmp_path / "file").write_text("")  # a file where the output directory should go
    argv = [a.replace("{policy}", str(zero_policy)).replace("{file}", str(tmp_path / "file"))
            for a in argv]

    def no_evaluation(*args, **kwargs):
        raise AssertionError("bad input must be refused before the evaluation runs")

    monkeypatch.setattr("dbhl.eval.evaluate.evaluate", no_evaluation)
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and "\n" not in err


def test_the_default_out_of_the_shipped_policy_is_outside_the_package(tmp_path, monkeypatch,
                                                                      zero_policy):
    monkeypatch.chdir(tmp_path)
    existed = (SHIPPED / "eval").exists()
    try:
        assert main(["eval", str(SHIPPED), "--terrains", "planar", "--widths", "1.0",
                     "--episodes", "1", "--duration", "0.04", "--json"]) == 0
        assert (tmp_path / "out" / "eval" / "dbhl-cpu" / "eval.json").is_file()
        assert (SHIPPED / "eval").exists() == existed  # nothing written into the package
    finally:
        if not existed and (SHIPPED / "eval").exists():
            shutil.rmtree(SHIPPED / "eval")
    from dbhl.cli.evaluate import default_out

    assert default_out(SHIPPED / "policy.json") == Path("out/eval/dbhl-cpu")
    assert default_out(zero_policy) == zero_policy / "eval"  # a writable directory: beside it
    def read_only(path, what="--out"):
        raise DbhlError(f"{what} {path} is not writable")

    monkeypatch.setattr("dbhl.cli.evaluate.check_writable_dir", read_only)
    assert default_out(zero_policy) == Path("out/eval") / zero_policy.name


def test_a_policy_json_that_does_not_match_its_onnx_is_refused(zero_policy, tmp_path, capsys):
    import shutil

    shutil.copy(zero_policy / "policy.onnx", tmp_path / "policy.onnx")
    contract = json.loads((zero_policy / "policy.json").read_text())
    contract["onnx"]["input_size"] = 47
    (tmp_path / "policy.json").write_text(json.dumps(contract))
    assert main(["eval", str(tmp_path)]) == 2
    assert "takes 279 observations but policy.json says 47" in capsys.readouterr().err


def test_the_kick_sweep_reads_the_kick_off_the_centre_of_mass(zero_policy):
    """Momentum: the kick adds Δv to every body, so the CoM's lateral velocity jumps by Δv, less
    what the soles' friction takes back within the control step it is read over; the CoM
    height and the stance are MuJoCo's at the home pose."""
    r = kick_sweep(zero_policy, (0.2, 0.6), phases=2, settle_s=0.1, window_s=0.3, speed=0.0)
    policy = OnnxPolicy(zero_policy)
    sim = sim_settings("eval", policy.contract)
    runner = SimToSim(policy, setting_terrain("planar", 1.0, EvalConfig()), 1,
                      timestep=sim.timestep, substeps=sim.substeps)
    m, d = runner.model, mujoco.MjData(runner.model)
    d.qpos[:] = runner.qpos0
    mujoco.mj_forward(m, d)
    com_z = d.subtree_com[m.body("pelvis").id, 2]
    half_stance = abs(d.site(SOLE_SITES["left"]).xpos[1] - d.subtree_com[m.body("pelvis").id, 1])
    for row in r["rows"]:
        assert row["fell_before"] == 0
        assert row["com_height"] == pytest.approx(com_z, abs=0.02)  # it sags a little
        v = row["capture_offset"] * np.sqrt(9.81 / row["com_height"])
        assert 0.85 * row["delta_vy"] < v <= row["delta_vy"]
    small, large = r["rows"]
    assert small["falls"] == 0 and 0.0 < small["com_travel"] < 0.1
    # the held pose does not step: its outermost sole stays where it stood
    assert small["foot_reach"] == pytest.approx(half_stance, abs=0.02)
    assert large["falls"] == 2 or large["com_travel"] > 2 * small["com_travel"]
    assert r["lip_limit"] is None and r["width"] is None


@pytest.mark.parametrize("legs", [[], ["--leg-collision"]])
def test_dbhl_eval_kick_sweep_writes_each_sweep(zero_policy, tmp_path, capsys, legs):
    out = tmp_path / "kicks"
    assert main(["eval", str(zero_policy), "--kick-sweep", "0.3", "--episodes", "2",
                 "--widths", "0.35", "--out", str(out), *legs]) == 0
    data = json.loads((out / "kicks.json").read_text())
    assert [s["width"] for s in data["sweeps"]] == [None, 0.35]
    for sweep in data["sweeps"]:
        assert sweep["leg_collision"] == bool(legs)
        (row,) = sweep["rows"]
        assert row["episodes"] == 2 and row["delta_vy"] == 0.3
        # the held pose topples before the kick at 3 s: nothing to measure, and the table says so
        assert row["fell_before"] == 2 and row["falls"] == 0 and row["com_travel"] is None
    text = capsys.readouterr().out
    assert "one sideways kick on open ground" in text and "the flat 0.35 m path" in text
    assert text.count("legs colliding") == (2 if legs else 0)
    assert text.count("| 0.30 | 0/0 (2 before it) | — |") == 2


def test_the_lip_ceiling_counts_the_kicks_before_the_success_distance():
    assert lip_ceiling(0.6) == 1.0  # no kick leaves the push range
    # with a limit of 0 only the episodes without a kick in the 4 m / 0.3 m/s = 13.3 s count:
    # kicks come as a Poisson process of mean interval 6 s, so e^(-13.3 / 6) = 0.11 of them
    none = lip_ceiling(0.0)
    assert 0.04 < none < 0.20
    assert none < lip_ceiling(0.3) < lip_ceiling(0.5) < 1.0
    # twice the speed, half the time to 4 m: e^(-6.7 / 6) = 0.33
    assert 0.22 < lip_ceiling(0.0, EvalConfig(speed=0.6)) < 0.45


def test_the_leg_gap_counts_the_upright_steps_of_each_world():
    gap = LegGap.empty(3)
    gap.update(np.array([0.05, -0.002, 0.01]), np.array([True, True, True]))
    gap.update(np.array([-0.004, 0.03, -0.5]), np.array([True, True, False]))  # world 2 fell
    np.testing.assert_allclose(gap.least, [-0.004, -0.002, 0.01])
    np.testing.assert_array_equal(gap.overlap_steps, [1, 1, 0])
    np.testing.assert_array_equal(gap.upright_steps, [2, 2, 1])
    summary = leg_gap_summary(gap.least, gap.overlap_steps, gap.upright_steps)
    assert summary["overlap_step_share"] == pytest.approx(2 / 5)
    assert summary["episodes_overlapping"] == 2 and summary["upright_steps"] == 5
    assert summary["deepest_overlap_m"] == pytest.approx(0.004)
    assert summary["median_deepest_overlap_m"] == pytest.approx(0.003)
    assert summary["least_gap_m"] == pytest.approx(-0.004)
    apart = leg_gap_summary(np.array([0.1]), np.array([0]), np.array([10]))
    assert apart["overlap_step_share"] == 0 and apart["deepest_overlap_m"] == 0


def test_the_leg_gap_is_read_until_each_fall(zero_policy):
    """The held default pose topples within seconds; until then the legs stand apart (each pair
    reads MuJoCo's distance at the last step), and the steps after a world's fall are not
    counted."""
    policy = OnnxPolicy(zero_policy)
    sim = sim_settings("eval", policy.contract)
    runner = SimToSim(policy, setting_terrain("flat", 0.35, EvalConfig()), 4,
                      timestep=sim.timestep, substeps=sim.substeps, leg_gap=True)
    out = runner.run(6.0, speed=0.3)
    assert out.fell.all()
    steps = np.rint(out.fall_time / policy.control_dt).astype(int) - 1  # upright before the fall
    np.testing.assert_array_equal(out.leg_gap.upright_steps, steps)
    assert (out.leg_gap.overlap_steps == 0).all() and (out.leg_gap.least > 0).all()
    m, data = runner.model, runner.sim.batch.get_data(0)
    pairs = [(m.sensor_objid[i], m.sensor_refid[i]) for i in range(m.nsensor)
             if m.sensor(i).name.startswith(LEG_GAP_PREFIX)]
    assert len(pairs) == 9
    least = min(mujoco.mj_geomDistance(m, data, a, b, LEG_GAP_CUTOFF, None) for a, b in pairs)
    assert least == pytest.approx(runner.sim.sensordata.numpy()[0, runner._gap_cols].min())
    assert SimToSim(policy, setting_terrain("flat", 0.35, EvalConfig()), 1,
                    timestep=sim.timestep, substeps=sim.substeps).run(0.1, 0.0).leg_gap is None

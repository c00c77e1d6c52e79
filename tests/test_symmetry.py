"""The mirror G on observations and actions: algebra, specific entries, rsl-rl's symmetry
extension, and a physical check on the MuJoCo H1-2 (mirrored state -> mirrored observation)."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
import torch
from rsl_rl.extensions import Symmetry
from rsl_rl.storage import RolloutStorage
from tensordict import TensorDict

from dbhl.errors import DbhlError
from dbhl.robot.build import default_joint_angles
from dbhl.robot.figures import load_figures
from dbhl.robot.mirror import controlled_mirror_map, mirror_map
from dbhl.scene import build_scene
from dbhl.task.observations import (
    BASE_ANG_VEL,
    COMMAND,
    HEIGHT_SCAN,
    JOINT_POS,
    JOINT_VEL,
    LAST_ACTION,
    PROJECTED_GRAVITY,
    ObservationManager,
    ObsGroup,
    ObsTerm,
    actor_group,
    critic_group,
    height_scan_points,
    height_scan_values,
    height_scan_xy,
    projected_gravity,
)
from dbhl.task.symmetry import (
    ObsMirror,
    SymmetryAugmentation,
    data_augmentation_func,
    mirror_action,
    mirror_observation,
    name_mirror,
)

FIGS = load_figures()
JOINTS = FIGS.controlled_joints
PRIVILEGED = (
    ObsTerm("base_lin_vel", 3, "polar", description="pelvis frame"),
    ObsTerm("base_height", 1, "scalar"),
    ObsTerm("foot_force", 6, "pair", inner="polar", description="world frame, [left, right]"),
    ObsTerm("foot_contact", 2, "pair"),
    ObsTerm("root_angmom", 3, "axial", description="world frame"),
    ObsTerm("kp_scale", 21, "joint_swap"),
)


def _j(name: str) -> int:
    return JOINTS.index(name)


@pytest.fixture(scope="module")
def groups() -> tuple[ObsGroup, ObsGroup]:
    return actor_group(), critic_group(PRIVILEGED)


# ---------------------------------------------------------------- algebra


def test_mirror_is_an_involution(groups):
    gen = torch.Generator().manual_seed(0)
    for g in (*groups, critic_group()):  # the last with the default privileged 70
        obs = torch.randn(64, g.dim, generator=gen)
        once = mirror_observation(g, obs)
        assert not torch.allclose(once, obs)
        assert torch.equal(mirror_observation(g, once), obs)
        assert torch.equal(mirror_observation(g.layout(), obs), once)  # from the layout alone
    a = torch.randn(64, 21, generator=gen)
    assert torch.equal(mirror_action(mirror_action(a)), a)
    m = ObsMirror.from_group(groups[0])
    assert m.dim == 279 and torch.equal(m(m(obs[:, :279])), obs[:, :279])


def test_mirror_fixes_a_symmetric_observation(groups):
    actor, critic = groups
    n, jm = 5, controlled_mirror_map()
    gen = torch.Generator().manual_seed(1)

    def symmetric_joint(x: torch.Tensor) -> torch.Tensor:
        return 0.5 * (x + jm.apply(x))

    hf = torch.randn(n, 17, 11, generator=gen)
    raw = {
        COMMAND: torch.tensor([[0.7, 0.0, 0.0]]).expand(n, -1),
        JOINT_POS: torch.zeros(n, 21),  # the default pose
        JOINT_VEL: torch.zeros(n, 21),
        BASE_ANG_VEL: torch.zeros(n, 3),
        PROJECTED_GRAVITY: torch.tensor([[0.0, 0.0, -1.0]]).expand(n, -1),
        LAST_ACTION: symmetric_joint(torch.randn(n, 21, generator=gen)),
        "base_lin_vel": torch.tensor([[0.4, 0.0, 0.1]]).expand(n, -1),
        "base_height": torch.ones(n, 1),
        "foot_force": torch.tensor([[1.0, 2.0, 300.0, 1.0, -2.0, 300.0]]).expand(n, -1),
        "foot_contact": torch.ones(n, 2),
        "root_angmom": torch.tensor([[0.0, 0.3, 0.0]]).expand(n, -1),
        "kp_scale": 1.0 + symmetric_joint(torch.rand(n, 21, generator=gen)).abs(),
        HEIGHT_SCAN: (0.5 * (hf + hf.flip(-1))).reshape(n, -1).clamp(-1, 1),
    }
    # a symmetric default pose: q0 itself is mirror-invariant
    q0 = torch.tensor([FIGS.joint(j).default_angle for j in JOINTS])
    assert torch.equal(jm.apply(q0), q0)
    m = ObservationManager([actor, critic], n).eval()
    for _ in range(3):
        out = m.compute(raw)
    for g in groups:
        assert torch.allclose(mirror_observation(g, out[g.name]), out[g.name], atol=1e-6)


def test_specific_entries(groups):
    actor, critic = groups
    s = actor.slices()
    obs = torch.randn(3, actor.dim, generator=torch.Generator().manual_seed(2))
    mo = mirror_observation(actor, obs)
    c = s[COMMAND].start
    assert torch.equal(mo[:, c], obs[:, c])
    assert torch.equal(mo[:, c + 1:c + 3], -obs[:, c + 1:c + 3])
    for k in range(4):  # every history step mirrored the same way
        w = s[BASE_ANG_VEL].start + 3 * k
        assert torch.equal(mo[:, w:w + 3], obs[:, w:w + 3] * torch.tensor([-1.0, 1.0, -1.0]))
        gr = s[PROJECTED_GRAVITY].start + 3 * k
        assert torch.equal(mo[:, gr:gr + 3], obs[:, gr:gr + 3] * torch.tensor([1.0, -1.0, 1.0]))
        for name in (JOINT_POS, JOINT_VEL, LAST_ACTION):
            q = s[name].start + 21 * k
            lh, rh = q + _j("left_hip_yaw_joint"), q + _j("right_hip_yaw_joint")
            assert torch.equal(mo[:, lh], -obs[:, rh]) and torch.equal(mo[:, rh], -obs[:, lh])
            lk, rk = q + _j("left_knee_joint"), q + _j("right_knee_joint")
            assert torch.equal(mo[:, lk], obs[:, rk])
            lr, rr = q + _j("left_shoulder_roll_joint"), q + _j("right_shoulder_roll_joint")
            assert torch.equal(mo[:, lr], -obs[:, rr])
            t = q + _j("torso_joint")
            assert torch.equal(mo[:, t], -obs[:, t])
    a = torch.randn(3, 21)
    ma = mirror_action(a)
    assert torch.equal(ma[:, _j("left_hip_yaw_joint")], -a[:, _j("right_hip_yaw_joint")])
    assert torch.equal(ma[:, _j("right_hip_pitch_joint")], a[:, _j("left_hip_pitch_joint")])

    cs = critic.slices()
    cobs = torch.randn(3, critic.dim, generator=torch.Generator().manual_seed(3))
    cm = mirror_observation(critic, cobs)
    assert torch.equal(cm[:, :279], mirror_observation(actor, cobs[:, :279]))
    v = cs["base_lin_vel"].start
    assert torch.equal(cm[:, v + 1], -cobs[:, v + 1]) and torch.equal(cm[:, v], cobs[:, v])
    f = cs["foot_force"].start  # [left xyz, right xyz] -> [right x, -y, z, left x, -y, z]
    assert torch.equal(cm[:, f:f + 6], cobs[:, [f + 3, f + 4, f + 5, f, f + 1, f + 2]]
                       * torch.tensor([1.0, -1.0, 1.0, 1.0, -1.0, 1.0]))
    fc = cs["foot_contact"].start
    assert torch.equal(cm[:, fc:fc + 2], cobs[:, [fc + 1, fc]])
    kp = cs["kp_scale"].start  # positive gains: swapped, never negated
    lh, rh = kp + _j("left_hip_yaw_joint"), kp + _j("right_hip_yaw_joint")
    assert torch.equal(cm[:, lh], cobs[:, rh])
    hf = cs[HEIGHT_SCAN]
    grid, mgrid = cobs[:, hf].reshape(3, 17, 11), cm[:, hf].reshape(3, 17, 11)
    assert torch.equal(mgrid, grid.flip(-1))


def test_name_mirror_and_custom_terms():
    names = ("pelvis", "left_hip_link", "right_hip_link", "torso_link")
    perm, sign = name_mirror(names)
    assert perm == (0, 2, 1, 3) and sign == (1.0, 1.0, 1.0, 1.0)
    g = ObsGroup("g", (ObsTerm("mass", 4, "custom", perm=perm, sign=sign),
                       ObsTerm("yaw", 1, "signed")))
    x = torch.tensor([[1.0, 2.0, 3.0, 4.0, 0.5]])
    assert mirror_observation(g, x).tolist() == [[1.0, 3.0, 2.0, 4.0, -0.5]]
    with pytest.raises(DbhlError):
        name_mirror(("left_hand",))


# ---------------------------------------------------------------- rsl-rl-lib's extension


def test_augmentation_matches_rsl_rl_symmetry_extension(groups):
    actor, critic = groups
    aug = SymmetryAugmentation({"policy": actor, "critic": critic})
    b = 16
    gen = torch.Generator().manual_seed(4)
    obs = TensorDict({"policy": torch.randn(b, actor.dim, generator=gen),
                      "critic": torch.randn(b, critic.dim, generator=gen)}, batch_size=[b])
    actions = torch.randn(b, 21, generator=gen)
    o2, a2 = aug(env=None, obs=obs, actions=actions)
    assert o2.batch_size == torch.Size([2 * b]) and a2.shape == (2 * b, 21)
    assert torch.equal(o2[:b]["policy"], obs["policy"])
    assert torch.equal(o2[b:]["critic"], mirror_observation(critic, obs["critic"]))
    assert torch.equal(a2[b:], mirror_action(actions))
    assert aug(obs=None, actions=actions)[0] is None and aug(obs=obs)[1] is None
    with pytest.raises(DbhlError):  # a group without a mirror is an error, not a pass-through
        aug(obs=TensorDict({"other": torch.zeros(b, 3)}, batch_size=[b]))

    class Env:  # the by-name entry point finds the augmentation on the env
        symmetry_augmentation = aug

    ext = Symmetry(env=Env(), data_augmentation_func="dbhl.task.symmetry:data_augmentation_func",
                   use_data_augmentation=True, use_mirror_loss=True, mirror_loss_coeff=1.0)
    batch = RolloutStorage.Batch(observations=obs, actions=actions, values=torch.zeros(b, 1),
                                 advantages=torch.randn(b, 1), returns=torch.zeros(b, 1),
                                 old_actions_log_prob=torch.zeros(b, 1))
    ext.augment_batch(batch, b)
    assert batch.observations.batch_size == torch.Size([2 * b])
    assert batch.advantages.shape[0] == 2 * b

    newest_q = slice(actor.slices()[JOINT_POS].stop - 21, actor.slices()[JOINT_POS].stop)

    def equivariant_actor(td: TensorDict) -> torch.Tensor:  # a(G o) = G a(o)
        return td["policy"][:, newest_q]

    assert ext.compute_loss(equivariant_actor, batch, b).item() < 1e-12
    w = torch.randn(actor.dim, 21, generator=gen)
    assert ext.compute_loss(lambda td: td["policy"] @ w, batch, b).item() > 1e-3
    with pytest.raises(DbhlError):
        data_augmentation_func(object(), obs=obs)


# ---------------------------------------------------------------- physical mirror on MuJoCo

REFLECT = np.diag([1.0, -1.0, 1.0])


def _full_inertia(m: mujoco.MjModel, b: int) -> np.ndarray:
    r = np.zeros(9)
    mujoco.mju_quat2Mat(r, m.body_iquat[b])
    r = r.reshape(3, 3)
    return r @ np.diag(m.body_inertia[b]) @ r.T


def _set_inertia(m: mujoco.MjModel, b: int, inertia: np.ndarray) -> None:
    w, v = np.linalg.eigh(inertia)
    if np.linalg.det(v) < 0:
        v[:, 0] *= -1
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, v.reshape(-1))
    m.body_iquat[b], m.body_inertia[b] = q, w


def _symmetrize_inertials(m: mujoco.MjModel) -> None:
    """Make the mass distribution exactly mirror-symmetric.

    The H1-2 figures are not: the torso's COM sits 2.8 mm off the x–z plane, the pelvis's 0.04
    mm, and the two wrist-roll links' COMs differ by 4.6 mm. That alone makes a mirrored state
    drift by ~2 mm / 0.03 rad/s in 0.2 s; this checks the mirror, not the figures.
    Geometry (joint frames, collision primitives) is already symmetric. With it the two worlds
    stay mirror images to rounding error, contacts included.
    """
    for b in range(1, m.nbody):
        name = m.body(b).name
        if name.startswith("right_"):
            continue
        if name.startswith("left_"):
            r = m.body("right_" + name.removeprefix("left_")).id
            m.body_mass[r], m.body_ipos[r] = m.body_mass[b], REFLECT @ m.body_ipos[b]
            _set_inertia(m, r, REFLECT @ _full_inertia(m, b) @ REFLECT)
        else:
            m.body_ipos[b, 1] = 0.0
            full = _full_inertia(m, b)
            _set_inertia(m, b, 0.5 * (full + REFLECT @ full @ REFLECT))
    mujoco.mj_setConst(m, mujoco.MjData(m))  # the constraint solver's inverse weights


def _mirror_state(qpos: np.ndarray, qvel: np.ndarray, mm) -> tuple[np.ndarray, np.ndarray]:
    """Reflect y -> -y. Free joint: position (x, -y, z); quaternion (w, -x, y, -z) (R -> M R M);
    world linear velocity (vx, -vy, vz); local angular velocity: the world one is axial,
    w -> -M w, and R'^T (-M w) = -M R^T w, so the local one maps (-wx, wy, -wz) too. Hinges:
    the mirror map over all 27 joints."""
    qp, qv = qpos.copy(), qvel.copy()
    qp[1], qp[4], qp[6] = -qp[1], -qp[4], -qp[6]
    qv[1], qv[3], qv[5] = -qv[1], -qv[3], -qv[5]
    qp[7:], qv[6:] = mm.apply(qpos[7:]), mm.apply(qvel[6:])
    return qp, qv


def _terrain_height(xy: torch.Tensor) -> torch.Tensor:
    """A made-up terrain, even in y (so it is its own mirror image), for the height scan."""
    x, y = xy[..., 0], xy[..., 1]
    return 0.1 * torch.sin(2.0 * x) + 0.4 * y * y + 0.05 * x * torch.cos(3.0 * y)


def _raw_terms(model: mujoco.MjModel, datas: list[mujoco.MjData], qadr: np.ndarray,
               vadr: np.ndarray, q0: np.ndarray, command: torch.Tensor,
               last_action: torch.Tensor, kp: torch.Tensor) -> dict[str, torch.Tensor]:
    """The raw terms from MuJoCo quantities, as the task computes them (batched over worlds)."""
    def sensor(name: str) -> torch.Tensor:
        return torch.tensor(np.stack([d.sensor(name).data for d in datas]))

    qpos = torch.tensor(np.stack([d.qpos for d in datas]))
    qvel = torch.tensor(np.stack([d.qvel for d in datas]))
    quat, pos = sensor("pelvis_quat"), sensor("pelvis_pos")
    contact = {s: sensor(f"{s}_foot_contact") for s in ("left", "right")}
    scan_xy = height_scan_xy(height_scan_points(dtype=torch.float64), pos, quat)
    return {
        COMMAND: command,
        JOINT_POS: qpos[:, qadr] - torch.tensor(q0),
        JOINT_VEL: qvel[:, vadr],
        BASE_ANG_VEL: sensor("pelvis_gyro"),
        PROJECTED_GRAVITY: projected_gravity(quat),
        LAST_ACTION: last_action,
        "base_lin_vel": sensor("pelvis_linvel"),
        "base_height": pos[:, 2:3],
        "foot_force": torch.cat((contact["left"][:, 1:4], contact["right"][:, 1:4]), dim=-1),
        "foot_contact": torch.stack((contact["left"][:, 0], contact["right"][:, 0]), -1).clamp(
            max=1.0),
        "root_angmom": sensor("root_angmom"),
        "kp_scale": kp,
        HEIGHT_SCAN: height_scan_values(pos[:, 2], _terrain_height(scan_xy)),
    }


def test_physical_mirror_on_mujoco(groups):
    actor, critic = groups
    model = build_scene()
    _symmetrize_inertials(model)
    mm27 = mirror_map(FIGS.motor_order)
    jm = controlled_mirror_map()
    qadr = np.array([model.joint(j).qposadr[0] for j in JOINTS])
    vadr = np.array([model.joint(j).dofadr[0] for j in JOINTS])
    ctrl_idx = np.array([model.actuator(j.removesuffix("_joint")).id for j in JOINTS])
    q0_all = default_joint_angles()
    q0 = q0_all[ctrl_idx]
    rng = np.random.default_rng(0)
    gen = torch.Generator().manual_seed(5)

    d = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, d, 0)
    d.qpos[:2] = rng.uniform(-1.0, 1.0, 2)
    d.qpos[2] += 0.01
    mujoco.mju_euler2Quat(d.qpos[3:7], np.array([0.05, -0.04, 0.6]), "xyz")
    d.qpos[7:] += rng.uniform(-0.1, 0.1, 27)
    d.qvel[:] = rng.normal(0.0, 0.3, model.nv)
    dm = mujoco.MjData(model)
    dm.qpos[:], dm.qvel[:] = _mirror_state(d.qpos, d.qvel, mm27)
    datas = [d, dm]
    for x in datas:
        mujoco.mj_forward(model, x)

    cmd = torch.tensor([[0.6, 0.15, -0.4]], dtype=torch.float64)
    command = torch.cat((cmd, cmd * torch.tensor([1.0, -1.0, -1.0])))
    kp = 0.8 + 0.4 * torch.rand(1, 21, generator=gen, dtype=torch.float64)
    kp = torch.cat((kp, jm.apply(kp).abs()))
    action = torch.zeros(2, 21, dtype=torch.float64)
    m = ObservationManager([actor, critic], 2, dtype=torch.float64).eval()

    def check(tol: float) -> None:
        out = m.compute(_raw_terms(model, datas, qadr, vadr, q0, command, action, kp))
        for g in groups:
            o = out[g.name]
            err = (o[1] - mirror_observation(g, o[:1])[0]).abs() / (1.0 + o[1].abs())
            for name, sl in g.slices().items():  # relative: foot forces are ~300 N
                assert err[sl].max().item() < tol, (g.name, name, err[sl].max().item())

    check(1e-9)  # the state itself: exact
    contacts_seen = 0.0
    for _ in range(10):  # 10 control steps x 4 substeps x 5 ms = 0.2 s
        a = 0.5 * torch.randn(1, 21, generator=gen, dtype=torch.float64)
        new_action = torch.cat((a, mirror_action(a)))
        for x, act in zip(datas, new_action, strict=True):
            ctrl = q0_all.copy()
            ctrl[ctrl_idx] = q0 + 0.25 * act.numpy()  # each world from its own action
            x.ctrl[:] = ctrl
            for _ in range(4):
                mujoco.mj_step(model, x)
        contacts_seen += d.sensor("left_foot_contact").data[0] + d.sensor(
            "right_foot_contact").data[0]
        action = new_action  # becomes the last action of the next observation
        check(1e-9)
    assert contacts_seen > 0  # the feet pushed on the floor during the check
    qm, vm = _mirror_state(d.qpos, d.qvel, mm27)
    assert np.abs(dm.qpos - qm).max() < 1e-10 and np.abs(dm.qvel - vm).max() < 1e-9

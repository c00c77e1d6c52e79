"""The H1-2 model against its figures and against physics computed independently of the model."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from dbhl.robot.build import (
    FEET,
    LEG_GAP_CUTOFF,
    LEG_GAP_PREFIX,
    SENSORS,
    SOLE_SITES,
    build_robot_spec,
    default_joint_angles,
)
from dbhl.robot.config import RobotModelConfig
from dbhl.robot.figures import load_figures
from dbhl.robot.mirror import controlled_mirror_map, mirror_map
from dbhl.scene import HOME_KEY, build_scene

FIGS = load_figures("h1_2")
G = 9.81


@pytest.fixture(scope="module")
def model() -> mujoco.MjModel:
    return build_scene()


def test_total_mass(model):
    pelvis = model.body("pelvis").id
    assert model.body_subtreemass[pelvis] == pytest.approx(66.98, rel=1e-3)
    # every link carries exactly its figure (geoms add no mass)
    for link in FIGS.links:
        assert model.body(link.name).mass[0] == pytest.approx(link.mass, abs=1e-9)


def test_joints_and_actuators_in_figure_order(model):
    hinges = [model.joint(i).name for i in range(model.njnt)
              if model.jnt_type[i] == mujoco.mjtJoint.mjJNT_HINGE]
    assert len(hinges) == 27 and model.nu == 27
    assert model.nq == 7 + 27 and model.nv == 6 + 27
    targets = [model.joint(model.actuator_trnid[i, 0]).name for i in range(model.nu)]
    assert targets == list(FIGS.motor_order) == hinges
    assert len(FIGS.controlled_joints) == 21
    assert FIGS.controlled_joints[0] == "left_hip_yaw_joint"
    assert FIGS.controlled_joints[12] == "torso_joint"
    assert FIGS.controlled_joints[-1] == "right_elbow_joint"
    assert not any("wrist" in j for j in FIGS.controlled_joints)
    # controlled joints appear in the motor order with the wrists skipped
    assert [j for j in FIGS.motor_order if "wrist" not in j] == list(FIGS.controlled_joints)


def test_actuators_are_pd_with_effort_limits(model):
    for i, name in enumerate(FIGS.motor_order):
        j = FIGS.joint(name)
        assert model.actuator_gainprm[i, 0] == j.kp
        assert model.actuator_biasprm[i, 1] == -j.kp and model.actuator_biasprm[i, 2] == -j.kd
        assert tuple(model.actuator_forcerange[i]) == (-j.effort_limit, j.effort_limit)
        jid = model.joint(name).id
        assert tuple(model.jnt_range[jid]) == pytest.approx(j.range)


def _quat_mul(a, b):
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])


def _quat_rot(q, v):
    qv = np.concatenate([[0.0], v])
    conj = q * np.array([1, -1, -1, -1])
    return _quat_mul(_quat_mul(q, qv), conj)[1:]


def test_zero_pose_kinematics_match_figure_origins(model):
    """Compose the figures' joint origins by hand; MuJoCo's FK must land on the same frames."""
    data = mujoco.MjData(model)
    data.qpos[3] = 1.0
    mujoco.mj_kinematics(model, data)
    frames = {None: (np.zeros(3), np.array([1.0, 0, 0, 0]))}
    for link in FIGS.links:
        ppos, pquat = frames[link.parent]
        if link.joint is None:
            pos, quat = ppos, pquat
        else:
            pos = ppos + _quat_rot(pquat, np.asarray(link.joint.origin_xyz))
            quat = _quat_mul(pquat, np.asarray(link.joint.origin_quat))
        frames[link.name] = (pos, quat)
        np.testing.assert_allclose(data.body(link.name).xpos, pos, atol=1e-6)
        # equal up to sign; the figures' quaternions carry 7 digits, MuJoCo normalizes them
        assert abs(abs(np.dot(data.body(link.name).xquat, quat / np.linalg.norm(quat))) - 1) < 1e-9
    # ankle-roll frames at the zero pose: 0.1632 + 0.4 + 0.4 + 0.02 below the pelvis
    for foot in FEET.values():
        assert data.body(foot).xpos[2] == pytest.approx(-(0.1632 + 0.8 + 0.02), abs=1e-9)


def test_home_keyframe_rests_soles_on_floor(model):
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key(HOME_KEY).id)
    mujoco.mj_forward(model, data)
    assert data.qpos[2] == pytest.approx(FIGS.standing_pelvis_height, abs=1e-3)
    np.testing.assert_allclose(data.ctrl, default_joint_angles())
    for site in SOLE_SITES.values():
        assert abs(data.site(site).xpos[2]) < 1e-6  # sole plane on the floor at z = 0
        assert abs(data.site(site).xmat.reshape(3, 3)[2, 2] - 1) < 1e-9  # flat
    # the feet are 0.163 m either side of the centreline: on a 0.25 m path they walk nearly in line
    assert data.site("left_sole").xpos[1] == pytest.approx(0.163, abs=2e-3)
    assert data.site("right_sole").xpos[1] == pytest.approx(-0.163, abs=2e-3)


def _stiff(model):
    m = model.__copy__()
    m.actuator_gainprm[:, 0] = 1000.0
    m.actuator_biasprm[:, 1] = -1000.0
    m.actuator_biasprm[:, 2] = -20.0
    return m


def test_stands_ten_seconds_under_stiff_hold(model):
    m = _stiff(model)
    data = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, data, m.key(HOME_KEY).id)
    heights, acc_world = [], []
    for _ in range(int(10.0 / m.opt.timestep)):
        mujoco.mj_step(m, data)
        heights.append(data.qpos[2])
        acc_world.append(_quat_rot(data.sensor("imu_quat").data, data.sensor("imu_acc").data))
    assert np.all(np.abs(np.array(heights) - FIGS.standing_pelvis_height) < 0.02)
    up = data.body("pelvis").xmat.reshape(3, 3)[:, 2]
    assert up[2] > 0.99
    # the IMU measures specific force a - g; averaged over 2 s of a bounded sway a ~ 0, so +g
    np.testing.assert_allclose(np.mean(acc_world[-400:], axis=0), [0, 0, G], atol=0.2)


def test_foot_contact_sensors_obey_newtons_law(model):
    """dP/dt = M g + ground reaction, with P from the COM-velocity sensor and the reaction from the
    two foot contact sensors (which report the force the foot exerts on the ground, world frame)."""
    m = _stiff(model)
    data = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, data, m.key(HOME_KEY).id)
    mass = m.body_subtreemass[m.body("pelvis").id]
    momentum, reaction = [], []
    for _ in range(300):
        mujoco.mj_step(m, data)  # sensors describe the state at the start of this step
        momentum.append(mass * data.sensor("root_linvel").data.copy())
        reaction.append(-(data.sensor("left_foot_contact").data[1:4]
                          + data.sensor("right_foot_contact").data[1:4]))
    momentum, reaction = np.array(momentum), np.array(reaction)
    dp = np.diff(momentum, axis=0) / m.opt.timestep
    residual = dp - (reaction[:-1] + mass * np.array([0.0, 0.0, -G]))
    assert np.abs(reaction[:, 2]).max() > 500  # the feet really carry the robot
    assert np.abs(residual).max() < 2.0  # N, against ~660 N of weight


def test_foot_contact_wrench_matches_mj_contact_force(model):
    """The sensors' wrench, moved to the world origin, equals the sum over the foot's contacts
    of mj_contactForce rotated out of each contact frame."""
    m = _stiff(model)
    data = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, data, m.key(HOME_KEY).id)
    for _ in range(300):
        mujoco.mj_step(m, data)
    mujoco.mj_forward(m, data)
    f6 = np.zeros(6)
    for side, foot in FEET.items():
        body = m.body(foot).id
        force, torque = np.zeros(3), np.zeros(3)  # ground on foot, about the origin
        for i in range(data.ncon):
            c = data.contact[i]
            b1, b2 = m.geom_bodyid[c.geom1], m.geom_bodyid[c.geom2]
            if body not in (b1, b2):
                continue
            mujoco.mj_contactForce(m, data, i, f6)
            frame = c.frame.reshape(3, 3)
            fw, tw = frame.T @ f6[:3], frame.T @ f6[3:]  # force of geom1 on geom2
            if b1 == body:
                fw, tw = -fw, -tw
            force += fw
            torque += np.cross(c.pos, fw) + tw
        s = data.sensor(f"{side}_foot_contact").data
        assert s[0] >= 3 and force[2] > 100
        np.testing.assert_allclose(-s[1:4], force, atol=1e-6)
        np.testing.assert_allclose(-(s[4:7] + np.cross(s[7:10], s[1:4])), torque, atol=1e-6)


def test_training_gains_cannot_hold_the_stand(model):
    """The ankle PD alone is too soft (2 x 40 N*m/rad against m*g*h ~ 610 N*m/rad); the stand is
    the policy's job."""
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key(HOME_KEY).id)
    for _ in range(int(4.0 / model.opt.timestep)):
        mujoco.mj_step(model, data)
    assert data.qpos[2] < FIGS.standing_pelvis_height - 0.2


def test_named_sensors_and_sites(model):
    names = {model.sensor(i).name for i in range(model.nsensor)}
    assert names == set(SENSORS)
    for site in ("pelvis", "imu", *SOLE_SITES.values()):
        assert model.site(site).id >= 0
    np.testing.assert_allclose(model.site("imu").pos, FIGS.imu_in_torso)
    assert model.site_bodyid[model.site("imu").id] == model.body("torso_link").id


def test_subtree_com_and_angular_momentum_match_independent_sums(model):
    """subtreecom / subtreelinvel / subtreeangmom against sums over links by hand."""
    rng = np.random.default_rng(0)
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, 0)
    data.qpos[7:] += rng.uniform(-0.3, 0.3, 27)
    data.qvel[:] = rng.normal(0, 1.0, model.nv)
    mujoco.mj_forward(model, data)
    bodies = range(1, model.nbody)
    mass = model.body_mass[1:]
    com = (mass[:, None] * data.xipos[1:]).sum(0) / mass.sum()
    np.testing.assert_allclose(data.sensor("root_com").data, com, atol=1e-9)
    vel = np.zeros((model.nbody - 1, 6))
    for i, b in enumerate(bodies):
        mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_BODY, b, vel[i], 0)
    lin, ang = vel[:, 3:], vel[:, :3]
    vcom = (mass[:, None] * lin).sum(0) / mass.sum()
    np.testing.assert_allclose(data.sensor("root_linvel").data, vcom, atol=1e-9)
    L = np.zeros(3)
    for i, b in enumerate(bodies):
        R = data.ximat[b].reshape(3, 3)
        inertia = R @ np.diag(model.body_inertia[b]) @ R.T
        L += mass[i] * np.cross(data.xipos[b] - com, lin[i] - vcom) + inertia @ ang[i]
    np.testing.assert_allclose(data.sensor("root_angmom").data, L, atol=1e-8)


def test_self_collision_off_and_soles_collide():
    spec = build_robot_spec()
    m = spec.compile()
    for a in range(m.ngeom):
        for b in range(m.ngeom):
            can = (m.geom_contype[a] & m.geom_conaffinity[b]) or (
                m.geom_contype[b] & m.geom_conaffinity[a])
            assert not can, (m.geom(a).name, m.geom(b).name)
    sole = FIGS.collision["sole_box"]
    for foot in ("left_foot", "right_foot"):
        g = m.geom(foot)
        assert g.type[0] == mujoco.mjtGeom.mjGEOM_BOX
        assert g.pos[2] - g.size[2] == pytest.approx(sole["bottom_z"])
        np.testing.assert_allclose(g.size, sole["half_size"])
    assert m.nmesh == 0  # primitives only


# ---- mirror map ----

def test_mirror_is_an_involution_and_fixes_the_default_pose():
    mm = controlled_mirror_map()
    q = np.random.default_rng(1).normal(size=(5, 21))
    np.testing.assert_allclose(mm.apply(mm.apply(q)), q)
    default = np.array([FIGS.joint(j).default_angle for j in FIGS.controlled_joints])
    np.testing.assert_allclose(mm.apply(default), default)
    assert mm.joints[mm.perm[0]] == "right_hip_yaw_joint" and mm.sign[0] == -1
    assert mm.sign[FIGS.controlled_joints.index("left_knee_joint")] == 1


def test_mirror_reflects_the_body_across_the_xz_plane(model):
    """Mirrored joint angles must put every link where the reflection y -> -y puts its twin."""
    mm = mirror_map(FIGS.motor_order)
    rng = np.random.default_rng(2)
    data = mujoco.MjData(model)
    for _ in range(5):
        q = rng.uniform(-0.4, 0.4, 27)
        data.qpos[:] = 0
        data.qpos[3] = 1
        data.qpos[7:] = q
        mujoco.mj_kinematics(model, data)
        pos = {model.body(b).name: data.xpos[b].copy() for b in range(1, model.nbody)}
        data.qpos[7:] = mm.apply(q)
        mujoco.mj_kinematics(model, data)
        for b in range(1, model.nbody):
            name = model.body(b).name
            twin = name.replace("left_", "@").replace("right_", "left_").replace("@", "right_")
            np.testing.assert_allclose(data.xpos[b], pos[twin] * [1, -1, 1], atol=1e-6)


def _can_collide(m: mujoco.MjModel, a: int, b: int) -> bool:
    return bool((m.geom_contype[a] & m.geom_conaffinity[b]) or
                (m.geom_contype[b] & m.geom_conaffinity[a]))


def _branch(m: mujoco.MjModel, body: int) -> int:
    """The child of the floating base whose subtree holds `body` (the base gives itself)."""
    while m.body_parentid[m.body_parentid[body]] != 0:
        body = m.body_parentid[body]
    return body


def _leg(m: mujoco.MjModel, g: int) -> str | None:
    """The leg a geom belongs to, read from the kinematic tree (not from body names): the
    branch of the floating base that ends in that side's foot."""
    branch = _branch(m, m.geom_bodyid[g])
    for side in ("left", "right"):
        if branch == _branch(m, m.geom_bodyid[m.geom(f"{side}_foot").id]):
            return side
    return None


def test_leg_collision_pairs_only_the_two_legs():
    """With leg collision on, a pair of geoms can touch iff it is robot–terrain or one geom of
    each leg; pairs within a leg and leg–upper-body pairs stay free, as without it."""
    m = build_scene(robot_cfg=RobotModelConfig(leg_collision=True))
    solid = [g for g in range(m.ngeom) if m.geom_contype[g] | m.geom_conaffinity[g]]
    world = {g for g in solid if m.geom_bodyid[g] == 0}
    legs = {g: _leg(m, g) for g in solid}
    assert {m.geom("left_foot").id, m.geom("right_foot").id} <= {g for g, s in legs.items() if s}
    assert {s for s in legs.values() if s} == {"left", "right"}
    for i, a in enumerate(solid):
        for b in solid[i + 1:]:
            if a in world and b in world:
                continue  # static terrain pairs are never tested
            expected = (a in world) != (b in world) or (
                legs[a] is not None and legs[b] is not None and legs[a] != legs[b])
            assert _can_collide(m, a, b) == expected, (m.geom(a).name, m.geom(b).name)


@pytest.mark.parametrize("on", [False, True])
def test_crossed_legs_stop_each_other_only_with_leg_collision(on):
    """The hips driven to cross the legs (roll ±0.4 rad, no gravity): without leg collision the
    knees pass through each other to the target; with it MuJoCo's contacts stop them short, and a
    foot pressing on the other foot is not read as foot-ground contact."""
    m = build_robot_spec(cfg=RobotModelConfig(leg_collision=on)).compile()
    m.opt.gravity[:] = 0.0
    d = mujoco.MjData(m)
    d.qpos[2] = 1.0
    names = [m.actuator(i).name for i in range(m.nu)]
    target = default_joint_angles().copy()
    target[names.index("left_hip_roll")], target[names.index("right_hip_roll")] = -0.4, 0.4
    d.ctrl[:] = target
    knees = (m.geom("left_knee_link_collision0").id, m.geom("right_knee_link_collision0").id)
    feet_touched = False
    for _ in range(400):
        mujoco.mj_step(m, d)
        pairs = {frozenset((m.geom(c.geom1).name, m.geom(c.geom2).name))
                 for c in d.contact[:d.ncon]}
        if frozenset(("left_foot", "right_foot")) in pairs:
            feet_touched = True
            assert d.sensor("left_foot_contact").data[0] == 0  # not on the ground
            assert d.sensor("right_foot_contact").data[0] == 0
        if not on:
            assert d.ncon == 0  # no floor, and nothing else collides
    overlap = mujoco.mj_geomDistance(m, d, *knees, 0.5, None)
    roll = d.qpos[m.jnt_qposadr[m.joint("left_hip_roll_joint").id]]
    if on:
        assert feet_touched and overlap > -0.03 and roll > -0.25
    else:
        assert overlap < -0.08 and roll == pytest.approx(-0.4, abs=0.03)


def _aligned_box_distance(pos_a, size_a, pos_b, size_b) -> float:
    """Signed distance of two boxes with axes along the world's (hand-derived): apart, the norm
    of the gaps along the separated axes; overlapping, minus the smallest overlap of the three."""
    gaps = np.abs(np.asarray(pos_a) - pos_b) - (np.asarray(size_a) + size_b)
    return float(np.linalg.norm(gaps.clip(0))) if (gaps > 0).any() else float(gaps.max())


def test_leg_gap_sensors_read_the_signed_distance_between_the_legs():
    """One sensor per left-leg and right-leg collision geom (the legs read from the kinematic
    tree), none without the option; on straight legs rolled in at the hips and back at the
    ankles the soles stay level boxes, and the sole-sole sensor reads their distance by hand,
    down to an overlap, and the cutoff beyond it."""
    assert not [n for n in _sensor_names(build_robot_spec().compile())
                if n.startswith(LEG_GAP_PREFIX)]
    m = build_robot_spec(cfg=RobotModelConfig(leg_gap_sensors=True)).compile()
    solid = [g for g in range(m.ngeom) if m.geom_contype[g] | m.geom_conaffinity[g]]
    sides = {s: [m.geom(g).name for g in solid if _leg(m, g) == s] for s in ("left", "right")}
    assert len(sides["left"]) == len(sides["right"]) >= 3  # thigh, shank, foot
    expected = {f"{LEG_GAP_PREFIX}{a}/{b}" for a in sides["left"] for b in sides["right"]}
    assert {n for n in _sensor_names(m) if n.startswith(LEG_GAP_PREFIX)} == expected
    d = mujoco.MjData(m)
    left, right = m.geom("left_foot").id, m.geom("right_foot").id
    read = []
    for roll in (0.0, -0.1, -0.12, -0.15, -0.18):
        d.qpos[2], d.qpos[7:] = 1.0, 0.0
        for side, sign in (("left", 1), ("right", -1)):
            d.qpos[m.jnt_qposadr[m.joint(f"{side}_hip_roll_joint").id]] = sign * roll
            d.qpos[m.jnt_qposadr[m.joint(f"{side}_ankle_roll_joint").id]] = -sign * roll
        mujoco.mj_forward(m, d)
        np.testing.assert_allclose(d.geom_xmat[[left, right]], np.tile(np.eye(3).ravel(), (2, 1)),
                                   atol=1e-12)  # level soles, axes along the world's
        hand = _aligned_box_distance(d.geom_xpos[left], m.geom_size[left],
                                     d.geom_xpos[right], m.geom_size[right])
        gap = d.sensor(f"{LEG_GAP_PREFIX}left_foot/right_foot").data[0]
        assert gap == pytest.approx(min(hand, LEG_GAP_CUTOFF), abs=1e-9)
        read.append(gap)
    assert read[0] == LEG_GAP_CUTOFF and read[1] < LEG_GAP_CUTOFF and read[-1] < read[-2] < 0


def _sensor_names(m: mujoco.MjModel) -> list[str]:
    return [m.sensor(i).name for i in range(m.nsensor)]

"""ZMP, ZML and ZMP-distance (dbhl.task.zmp) against physics computed independently of it."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
import torch

from dbhl.robot.build import FEET
from dbhl.scene import HOME_KEY, build_scene
from dbhl.task.momentum import angular_momentum_about_origin, linear_momentum, momentum_rate
from dbhl.task.zmp import (
    DISTANCE_CAP,
    MIN_NORMAL_FORCE,
    foot_contact,
    ground_wrench,
    support_centre,
    wrench_from_momentum,
    zmp_distance,
    zmp_from_momentum,
    zmp_from_wrench,
    zmp_reward,
)

G = 9.81
T = torch.float64
# slices of one recorded row (see _record)
_FEET = slice(0, 20)  # left and right foot contact sensors, 10 each
_COM, _VCOM, _LCOM = slice(20, 23), slice(23, 26), slice(26, 29)
_SOLES = slice(29, 35)


@pytest.fixture(scope="module")
def scene() -> mujoco.MjModel:
    return build_scene()


def _stiff(model: mujoco.MjModel, arms: bool = True) -> mujoco.MjModel:
    """The stiff hold of tests/test_robot.py (kp 1000, kv 20), with the ankles at kv 5: at kv 20
    the feet rock on the floor at ~7 Hz (vertical force dropping to 0 every few steps), so the
    robot never comes to rest. arms=False leaves arms at their training gains (see below)."""
    m = model.__copy__()
    ids = [i for i in range(m.nu) if arms or not _is_arm(m, i)]
    m.actuator_gainprm[ids, 0] = 1000.0
    m.actuator_biasprm[ids, 1] = -1000.0
    m.actuator_biasprm[ids, 2] = -20.0
    m.actuator_biasprm[_ids(m, "ankle"), 2] = -5.0
    return m


def _ids(m: mujoco.MjModel, *words: str) -> list[int]:
    return [i for i in range(m.nu) if any(w in m.actuator(i).name for w in words)]


def _is_arm(m: mujoco.MjModel, i: int) -> bool:
    return any(w in m.actuator(i).name for w in ("shoulder", "elbow", "wrist"))


def _record(d: mujoco.MjData) -> np.ndarray:
    names = ("left_foot_contact", "right_foot_contact", "root_com", "root_linvel", "root_angmom",
             "left_sole_pos", "right_sole_pos")
    return np.concatenate([d.sensor(n).data for n in names])


def _floor_cop(m: mujoco.MjModel, d: mujoco.MjData) -> tuple[np.ndarray, np.ndarray, float]:
    """Centre of pressure from mj_contactForce over ALL robot-floor contacts.

    Returns the textbook CoP sum(p_i f_iz) / sum(f_iz), the exact zero-moment point on z = 0
    (moment balance including the tangential forces, which act at the contacts' z, about half
    the penetration below the floor), and the bound on their difference,
    sum(|z_i| |f_i,xy|) / sum(f_iz).
    """
    floor = m.geom("floor").id
    f6 = np.zeros(6)
    num_simple, num_exact, fz, slack = np.zeros(2), np.zeros(2), 0.0, 0.0
    for i in range(d.ncon):
        c = d.contact[i]
        if floor not in (c.geom1, c.geom2):
            continue
        mujoco.mj_contactForce(m, d, i, f6)
        frame = c.frame.reshape(3, 3)
        f, tau = frame.T @ f6[:3], frame.T @ f6[3:]  # geom1 on geom2, world frame
        if c.geom2 == floor:
            f, tau = -f, -tau  # floor on robot
        x, y, z = c.pos
        num_simple += (x * f[2], y * f[2])
        num_exact += (x * f[2] - z * f[0] - tau[1], y * f[2] - z * f[1] + tau[0])
        fz += f[2]
        slack += abs(z) * np.hypot(f[0], f[1])
    fz = max(fz, 1e-12)
    return num_simple / fz, num_exact / fz, slack / fz


def _settle_and_excite(m: mujoco.MjModel, seed: int, amp: dict[str, float], *, smooth: float,
                       steps: int = 500, settle: int = 100) -> dict[str, np.ndarray]:
    """Stand, then random PD targets around the default, one draw per control step (4 physics
    steps), low-passed by `smooth` (1 = fresh draw each time). Records, after every mj_step, the
    sensors (they describe the state at the start of that step) and the floor CoP of the same
    contact forces."""
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key(HOME_KEY).id)
    rng = np.random.default_rng(seed)
    default, noise = d.ctrl.copy(), np.zeros(m.nu)
    scale = np.zeros(m.nu)
    for words, a in amp.items():
        scale[_ids(m, *words.split())] = a
    rows, simple, exact, slack, height = [], [], [], [], []
    for k in range(steps):
        if k >= settle and k % 4 == 0:
            noise += smooth * (scale * rng.uniform(-1.0, 1.0, m.nu) - noise)
        d.ctrl[:] = default + noise
        mujoco.mj_step(m, d)
        rows.append(_record(d))
        s, e, b = _floor_cop(m, d)
        simple.append(s)
        exact.append(e)
        slack.append(b)
        height.append(d.qpos[2])
    return {"rows": np.array(rows), "cop": np.array(simple), "cop_exact": np.array(exact),
            "slack": np.array(slack), "height": np.array(height),
            "mass": m.body_subtreemass[m.body("pelvis").id], "dt": m.opt.timestep}


def _wrench(rows: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
    return ground_wrench(torch.tensor(rows[:, _FEET], dtype=T).reshape(-1, 2, 10))


def _momentum_zmp(run: dict) -> torch.Tensor:
    """ZMP at z = 0 from one-step forward differences of P = M v_com and
    L_origin = L_com + p_com x M v_com; row k pairs with the contact forces of row k."""
    r = torch.tensor(run["rows"], dtype=T)
    mass = torch.full((len(r),), run["mass"], dtype=T)
    com, v, l_com = r[:, _COM], r[:, _VCOM], r[:, _LCOM]
    P = linear_momentum(mass, v)
    L = angular_momentum_about_origin(l_com, mass, com, v)
    dP = momentum_rate(P[:-1], P[1:], run["dt"])
    dL = momentum_rate(L[:-1], L[1:], run["dt"])
    return zmp_from_momentum(0.0, mass[:-1], com[:-1], dP, dL)


# ---- (a) standing still ----

def test_standing_zmp_is_the_com_ground_projection(scene):
    """At rest f = -M g and tau = -p_com x M g, so the ZMP at z = 0 is the COM's projection.
    The stiff hold leaves a slow, lightly damped fore-aft sway (period ~1.5 s); while it lasts
    the ZMP leads the COM by -h a_x / g - dL_com,y / (M g) (~1 cm at 2 s). After 12 s it has
    decayed: every sample of the last 2 s is within 5 mm and their force-weighted mean within
    1 mm (over a window the mean acceleration is only (v_end - v_start) / window)."""
    m = _stiff(scene)
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key(HOME_KEY).id)
    rows = []
    for _ in range(int(12.0 / m.opt.timestep)):
        mujoco.mj_step(m, d)
        rows.append(_record(d))
    rows = np.array(rows[-int(2.0 / m.opt.timestep):])
    force, torque = _wrench(rows)
    zmp = zmp_from_wrench(0.0, force, torque).numpy()
    com = rows[:, _COM]
    assert np.all(force[:, 2].numpy() > 0.9 * 657)  # both feet carry it: a quiet stand
    err = zmp[:, :2] - com[:, :2]
    assert np.abs(err).max() < 5e-3
    fz = force[:, 2].numpy()
    mean_err = (err * fz[:, None]).sum(0) / fz.sum()
    assert np.abs(mean_err).max() < 1e-3
    np.testing.assert_allclose(zmp[:, 2], 0.0)
    # at rest the one-step momentum differences are exact to round-off (measured < 1e-9 m)
    run = {"rows": rows, "mass": m.body_subtreemass[m.body("pelvis").id], "dt": m.opt.timestep}
    np.testing.assert_allclose(_momentum_zmp(run).numpy(), zmp[:-1], atol=1e-6)


def test_standing_zmp_distance_is_small_and_valid(scene):
    """The full pipeline on the quiet stand: both soles in contact, p_csp at their midpoint, the
    ZML point at its height a few cm from it (the COM sits ahead of the ankles' midpoint)."""
    m = _stiff(scene)
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key(HOME_KEY).id)
    for _ in range(int(4.0 / m.opt.timestep)):
        mujoco.mj_step(m, d)
    rows = torch.tensor(_record(d), dtype=T)[None]
    feet = rows[:, _FEET].reshape(-1, 2, 10)
    soles = rows[:, _SOLES].reshape(-1, 2, 3)
    contact = foot_contact(feet)
    assert contact.all()
    force, torque = ground_wrench(feet)
    res = zmp_distance(force, torque, soles, contact, ground_z=0.0)
    assert bool(res.valid.all())
    torch.testing.assert_close(res.p_csp, soles.mean(dim=1))
    torch.testing.assert_close(res.zmp, zmp_from_wrench(res.p_csp[:, 2], force, torque))
    assert float(res.distance[0]) < 0.05
    torch.testing.assert_close(res.zmp_ground, zmp_from_wrench(0.0, force, torque))


# ---- (b) randomized actions on flat ground ----

_JUMPY = {"hip knee": 0.05, "torso shoulder elbow wrist": 0.3}  # ankle noise tips it over
_SMOOTH = {"hip knee": 0.1, "torso shoulder elbow wrist": 0.5}


@pytest.fixture(scope="module")
def jumpy(scene) -> dict:
    """Fresh uniform targets every control step, every joint stiff: impacts, hops (f_z -> 0 on
    some steps), up to ~8 mm penetration, ZMP up to ~25 cm from the COM's projection."""
    return _settle_and_excite(_stiff(scene), seed=0, amp=_JUMPY, smooth=1.0)


@pytest.fixture(scope="module")
def smooth(scene) -> dict:
    """Low-passed targets (time constant ~0.2 s), arms at their training gains: still a ZMP
    ~3-4 cm (median) from the COM's projection, but motion a one-step difference resolves."""
    return _settle_and_excite(_stiff(scene, arms=False), seed=1, amp=_SMOOTH, smooth=0.1)


@pytest.mark.parametrize("name", ["jumpy", "smooth"])
def test_zmp_from_wrench_is_the_centre_of_pressure(name, request):
    """Sensors -> ground_wrench -> zmp_from_wrench at z = 0 against mj_contactForce over every
    robot-floor contact. Against the exact zero-moment point on z = 0 the two are the same
    contact forces summed differently: 1e-6 m (round-off). Against the textbook CoP
    sum(p f_z) / sum(f_z), which drops the moment of tangential forces acting at the contacts'
    z (~ -penetration / 2), they differ by at most sum|z_i||f_xy,i| / sum f_z per step."""
    run = request.getfixturevalue(name)
    assert run["height"].min() > 0.9  # stood throughout: feet are the only contacts
    force, torque = _wrench(run["rows"])
    valid = force[:, 2].numpy() >= MIN_NORMAL_FORCE
    assert valid.mean() > 0.95
    zmp = zmp_from_wrench(0.0, force, torque).numpy()[valid, :2]
    np.testing.assert_allclose(zmp, run["cop_exact"][valid], atol=1e-6)
    gap = np.linalg.norm(zmp - run["cop"][valid], axis=1)
    assert np.all(gap <= run["slack"][valid] * math.sqrt(2) + 1e-9)
    assert np.median(gap) < 1e-3


def test_zmp_from_momentum_differences_is_the_centre_of_pressure(smooth):
    """Eq. (4)-(5) with dP, dL from one-step differences of M v_com and L_origin against the
    same CoP: median < 2 mm, every step < 15 mm (measured 1.2 and 5.3 mm), while the ZMP
    itself moves a median ~3 cm and up to ~14 cm from the COM's projection (a wrong dL term
    could not pass). The error is the forward difference's O(dt) in the velocity-product
    (J-dot v) terms; implicit PD damping adds nothing: it is internal and acts on hinge dofs
    only, so the free-joint rows (Newton-Euler of the whole robot) integrate exactly (residual
    ~1e-4 N m while settling). With every joint at kp 1000 and fresh targets each control step
    (the jumpy rollout) the same difference errs by a median ~3 cm and up to metres: see
    docs/task.md."""
    zmp = _momentum_zmp(smooth).numpy()[:, :2]
    force, _ = _wrench(smooth["rows"][:-1])
    valid = force[:, 2].numpy() >= MIN_NORMAL_FORCE
    assert valid.all()
    err = np.linalg.norm(zmp - smooth["cop"][:-1], axis=1)
    com = smooth["rows"][:-1, _COM][:, :2]
    lead = np.linalg.norm(smooth["cop"][:-1] - com, axis=1)
    assert np.median(lead[100:]) > 0.02 and lead.max() > 0.08
    assert np.median(err) < 2e-3
    assert err.max() < 15e-3


# ---- (c) hand-derived cases ----

def _rigid_body_case(n: int = 64, seed: int = 0):
    """Random rigid bodies: COM position, linear acceleration, rate of angular momentum about the
    COM. dP = M a, dL_origin = p x M a + dL_com (d/dt of p x M v is v x M v + p x M a)."""
    g = torch.Generator().manual_seed(seed)
    mass = 5.0 + 50.0 * torch.rand(n, generator=g, dtype=T)
    com = torch.randn(n, 3, generator=g, dtype=T) * torch.tensor([1.0, 1.0, 0.2], dtype=T)
    com[:, 2] += 0.8
    acc = torch.randn(n, 3, generator=g, dtype=T) * 2.0
    dl_com = torch.randn(n, 3, generator=g, dtype=T) * 5.0
    dP = mass[:, None] * acc
    dL = torch.cross(com, dP, dim=-1) + dl_com
    return mass, com, acc, dl_com, dP, dL


def _expected_zmp(z, mass, com, acc, dl_com):
    """Moment balance about (x, y, z): x = x_c - (z_c - z) a_x / (g + a_z) - dL_com,y / (M (g +
    a_z)), y = y_c - (z_c - z) a_y / (g + a_z) + dL_com,x / (M (g + a_z))."""
    gz = G + acc[:, 2]
    x = com[:, 0] - (com[:, 2] - z) * acc[:, 0] / gz - dl_com[:, 1] / (mass * gz)
    y = com[:, 1] - (com[:, 2] - z) * acc[:, 1] / gz + dl_com[:, 0] / (mass * gz)
    return torch.stack([x, y, torch.full_like(x, z)], dim=-1)


def test_point_mass_zmp_is_xc_minus_h_a_over_g():
    """A point mass at height h accelerating horizontally by a: ZMP at x_c - h a / g."""
    mass = torch.tensor([60.0, 60.0], dtype=T)
    com = torch.tensor([[0.3, -0.1, 0.9], [0.0, 0.2, 1.1]], dtype=T)
    acc = torch.tensor([[1.5, 0.0, 0.0], [-2.0, 0.5, 0.0]], dtype=T)
    dP = mass[:, None] * acc
    dL = torch.cross(com, dP, dim=-1)
    want = torch.stack([com[:, 0] - com[:, 2] * acc[:, 0] / G,
                        com[:, 1] - com[:, 2] * acc[:, 1] / G, torch.zeros(2, dtype=T)], dim=-1)
    torch.testing.assert_close(zmp_from_momentum(0.0, mass, com, dP, dL, g=G), want)
    force, torque = wrench_from_momentum(mass, com, dP, dL, g=G)
    torch.testing.assert_close(zmp_from_wrench(0.0, force, torque), want)


@pytest.mark.parametrize("z", [0.0, 0.15, -0.3])
def test_rigid_body_zml_both_formulas(z):
    """Both formulas against the hand-derived moment balance, at several heights of the ZML."""
    mass, com, acc, dl_com, dP, dL = _rigid_body_case()
    want = _expected_zmp(z, mass, com, acc, dl_com)
    torch.testing.assert_close(zmp_from_momentum(z, mass, com, dP, dL, g=G), want)
    force, torque = wrench_from_momentum(mass, com, dP, dL, g=G)
    torch.testing.assert_close(zmp_from_wrench(z, force, torque), want)
    # per-world heights
    zs = torch.linspace(-0.2, 0.4, len(mass), dtype=T)
    torch.testing.assert_close(zmp_from_wrench(zs, force, torque),
                               zmp_from_momentum(zs, mass, com, dP, dL, g=G))


def test_zml_is_the_line_of_action_of_the_ground_force():
    """For dL_com = 0 the ZML passes through the COM along the ground force f."""
    mass, com, acc, _, dP, _ = _rigid_body_case(seed=1)
    dL = torch.cross(com, dP, dim=-1)
    force, torque = wrench_from_momentum(mass, com, dP, dL, g=G)
    torch.testing.assert_close(zmp_from_wrench(com[:, 2], force, torque), com)
    p0, p1 = zmp_from_wrench(0.0, force, torque), zmp_from_wrench(1.0, force, torque)
    torch.testing.assert_close(p1 - p0, force / force[:, 2:3])


def _pushed_box(push: float) -> mujoco.MjModel:
    """A 10 kg box (0.6 x 0.4 x 0.2 m) on a plane, μ = 0.5, with a contact sensor of the robot's
    foot-sensor layout (dbhl.robot.build) on it."""
    spec = mujoco.MjSpec()
    spec.option.timestep = 0.002
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 1], friction=[0.5, 0, 0])
    body = spec.worldbody.add_body(name="box", pos=[0, 0, 0.1])
    body.add_freejoint()
    body.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.3, 0.2, 0.1], mass=10.0,
                  friction=[0.5, 0, 0])
    fields = mujoco.mjtConDataField
    bits = sum(1 << int(f) for f in (fields.mjCONDATA_FOUND, fields.mjCONDATA_FORCE,
                                     fields.mjCONDATA_TORQUE, fields.mjCONDATA_POS))
    spec.add_sensor(name="contact", type=mujoco.mjtSensor.mjSENS_CONTACT,
                    objtype=mujoco.mjtObj.mjOBJ_BODY, objname="box", intprm=[bits, 3, 1])
    spec.add_sensor(name="com", type=mujoco.mjtSensor.mjSENS_SUBTREECOM,
                    objtype=mujoco.mjtObj.mjOBJ_BODY, objname="box")
    return spec.compile()


@pytest.mark.parametrize("push", [0.0, 0.2, -0.35])
def test_box_pushed_at_its_com_shifts_the_ground_zmp(push):
    """A box at rest pushed horizontally at its COM by F = push * m g (below friction): the
    ground force balances weight and push and, with no net moment, its line passes through
    the COM, so on the floor the ZMP (CoP) sits at x_c + z_c F / (m g). Friction is soft in
    MuJoCo (the box creeps ~1 mm/s): 1e-4 m. The push is an external force besides the ground,
    so the momentum-based ZMP would stay at x_c (a = 0): the wrench path sees the real CoP."""
    m = _pushed_box(push)
    d = mujoco.MjData(m)
    box = m.body("box").id
    weight = m.body_mass[box] * -m.opt.gravity[2]
    for k in range(400):
        d.xfrc_applied[box, 0] = min(k / 200, 1.0) * push * weight  # ramp: no impact
        mujoco.mj_step(m, d)
    mujoco.mj_forward(m, d)
    sensor = torch.tensor(d.sensor("contact").data, dtype=T)[None, None]
    force, torque = ground_wrench(sensor)
    zmp = zmp_from_wrench(0.0, force, torque)[0].numpy()
    com = d.sensor("com").data
    np.testing.assert_allclose(force[0].numpy(), [-push * weight, 0.0, weight], rtol=1e-4,
                               atol=1e-3)
    np.testing.assert_allclose(zmp[:2], [com[0] + com[2] * push, com[1]], atol=1e-4)


# ---- support centre, contact, no-support rule ----

def test_support_centre_weights_feet_by_contact():
    left, right = torch.tensor([0.1, 0.15, 0.0], dtype=T), torch.tensor([0.3, -0.15, 0.1],
                                                                          dtype=T)
    soles = torch.stack([left, right])[None].expand(4, 2, 3)
    contact = torch.tensor([[True, True], [True, False], [False, True], [False, False]])
    p = support_centre(soles, contact, eps=1e-3)
    mid = (left + right) / 2
    torch.testing.assert_close(p[0], mid)
    torch.testing.assert_close(p[3], mid)  # no contact: eps weights only -> midpoint
    w = 1e-3 / (1 + 2e-3)  # the other foot's share with one foot down
    torch.testing.assert_close(p[1], left + w * (right - left))
    torch.testing.assert_close(p[2], right + w * (left - right))
    torch.testing.assert_close(support_centre(soles, contact.to(T)), p)  # float indicators


def test_foot_contact_from_force_norm():
    fc = torch.zeros(3, 2, 10, dtype=T)
    fc[0, 0, 1:4] = torch.tensor([0.0, 0.0, 300.0])
    fc[1, 1, 1:4] = torch.tensor([0.6, 0.6, 0.6])  # |f| = 1.04 N > 1 N
    fc[2, :, 1:4] = 0.5  # |f| = 0.87 N: round-off, not contact
    assert foot_contact(fc).tolist() == [[True, False], [False, True], [False, False]]
    assert foot_contact(fc, threshold_newton=0.5).tolist() == [[True, False], [False, True],
                                                               [True, True]]


def test_ground_wrench_moves_each_foot_wrench_to_the_origin():
    """Two feet with known point forces: the ground pushes up with -F at p, torque -(T + p x F)."""
    fc = torch.zeros(1, 2, 10, dtype=T)
    fc[0, 0] = torch.tensor([4, 10.0, 0.0, -300.0, 0.0, 0.0, 0.0, 0.1, 0.15, 0.0])
    fc[0, 1] = torch.tensor([4, -5.0, 0.0, -200.0, 0.0, 2.0, 0.0, 0.0, -0.15, 0.0])
    force, torque = ground_wrench(fc)
    torch.testing.assert_close(force[0], torch.tensor([-5.0, 0.0, 500.0], dtype=T))
    left = torch.cross(torch.tensor([0.1, 0.15, 0.0], dtype=T),
                       torch.tensor([-10.0, 0.0, 300.0], dtype=T), dim=0)
    right = torch.cross(torch.tensor([0.0, -0.15, 0.0], dtype=T),
                        torch.tensor([5.0, 0.0, 200.0], dtype=T), dim=0)
    torch.testing.assert_close(torque[0], left + right - torch.tensor([0.0, 2.0, 0.0], dtype=T))
    # the ZMP is then the force-weighted mean of the two points, shifted by the foot torque
    zmp = zmp_from_wrench(0.0, force, torque)[0]
    torch.testing.assert_close(zmp[0], torch.tensor((300 * 0.1 + 2.0) / 500, dtype=T))
    torch.testing.assert_close(zmp[1], torch.tensor((300 * 0.15 - 200 * 0.15) / 500, dtype=T))


def test_no_support_gives_capped_distance_and_no_nan():
    """Flight (no contact), a foot brushing the floor (f_z below the threshold), a NaN wrench
    (an unstable world), pulling up (f_z < 0): invalid, distance = cap, r_zmp ~ 0, all finite."""
    n = 5
    fc = torch.zeros(n, 2, 10, dtype=T)
    fc[1, 0, 1:4] = torch.tensor([3.0, 0.0, -20.0])  # 20 N up on the robot: below 50 N
    fc[2, 0, 1:4] = float("nan")
    fc[3, 0, 1:4] = torch.tensor([0.0, 0.0, 400.0])  # the ground pulling the robot down
    fc[4, 0, 1:4] = torch.tensor([0.0, 0.0, -600.0])  # a normal stance foot, for contrast
    fc[4, 0, 7:10] = torch.tensor([0.05, 0.15, 0.0])
    soles = torch.tensor([[0.05, 0.15, 0.0], [0.05, -0.15, 0.0]], dtype=T).expand(n, 2, 3)
    force, torque = ground_wrench(fc)
    res = zmp_distance(force, torque, soles, foot_contact(fc), ground_z=0.0)
    assert res.valid.tolist() == [False, False, False, False, True]
    for t in (res.distance, res.zmp, res.p_csp, res.zmp_ground):
        assert torch.isfinite(t).all()
    assert res.distance[:4].tolist() == [DISTANCE_CAP] * 4
    assert float(zmp_reward(res.distance[:4]).max()) < 1e-8
    torch.testing.assert_close(res.zmp[:4], res.p_csp[:4])
    # the stance world: ZMP under the left sole, p_csp within eps of it
    assert float(res.distance[4]) < 1e-3 and float(zmp_reward(res.distance[4])) > 0.98


def test_zmp_distance_measures_at_the_support_height():
    """A slanted ZML (ground force with a horizontal part): the distance is taken at the height
    of p_csp, not at z = 0 (a raised walkway, a stair)."""
    force = torch.tensor([[100.0, -50.0, 500.0]], dtype=T)
    through = torch.tensor([[0.02, 0.01, 0.0]], dtype=T)  # the ZML's point on z = 0
    torque = torch.cross(through, force, dim=-1)
    h = 0.3
    soles = torch.tensor([[[0.1, 0.1, h], [0.1, -0.1, h]]], dtype=T)
    contact = torch.ones(1, 2, dtype=torch.bool)
    res = zmp_distance(force, torque, soles, contact, ground_z=0.0)
    at_h = through[0] + h * force[0] / force[0, 2]
    torch.testing.assert_close(res.zmp[0], at_h)
    torch.testing.assert_close(res.zmp_ground[0], through[0])
    want = torch.linalg.vector_norm(at_h[:2] - torch.tensor([0.1, 0.0], dtype=T))
    torch.testing.assert_close(res.distance[0], want)
    # far ZMPs are clipped to the cap even when valid
    far = zmp_distance(force, torque + torch.tensor([0.0, -1e4, 0.0], dtype=T), soles, contact)
    assert bool(far.valid[0]) and float(far.distance[0]) == DISTANCE_CAP and far.zmp_ground is None


def test_zmp_reward_is_eq7():
    d = torch.tensor([0.0, 0.05, 0.1], dtype=T)
    torch.testing.assert_close(zmp_reward(d), torch.exp(-d / 0.05))
    torch.testing.assert_close(zmp_reward(d, scale=0.1)[2], torch.tensor(math.exp(-1.0), dtype=T))


def test_batched_float32_and_device_agnostic():
    """No host syncs or device-specific code: the whole path runs on the meta device, and keeps
    float32."""
    for device, dtype in (("meta", torch.float32), ("cpu", torch.float32)):
        fc = torch.zeros(7, 2, 10, device=device, dtype=dtype)
        soles = torch.zeros(7, 2, 3, device=device, dtype=dtype)
        force, torque = ground_wrench(fc)
        res = zmp_distance(force, torque, soles, foot_contact(fc), ground_z=0.0)
        assert res.distance.shape == (7,) and res.zmp.shape == (7, 3)
        assert res.distance.dtype == dtype and res.distance.device.type == device
        mass = torch.ones(7, device=device, dtype=dtype)
        z = zmp_from_momentum(0.0, mass, soles[:, 0], soles[:, 1], soles[:, 1])
        assert z.shape == (7, 3) and z.device.type == device


def test_feet_names_match_the_sensors(scene):
    """The foot order the task stacks (left, right) is the robot's FEET order."""
    assert list(FEET) == ["left", "right"]
    for side in FEET:
        assert scene.sensor(f"{side}_foot_contact").dim[0] == 10

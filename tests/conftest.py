import os

import mujoco
import pytest
import torch

# Tests must not depend on the machine's core count or render windows.
os.environ.setdefault("MPLBACKEND", "Agg")

# Skip reasons of tests that need offscreen OpenGL and the mp4 writer (tests/test_play.py).
# Where DBHL_REQUIRE_GL=1 (CI installs EGL and sets it) such a skip is a failure instead.
GL_SKIP_REASONS = ("offscreen GL unavailable", "mp4 needs the viz extra")


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item, call):
    report = yield
    if report.skipped and os.environ.get("DBHL_REQUIRE_GL") == "1":
        reason = report.longrepr[2] if isinstance(report.longrepr, tuple) else ""
        if any(r in reason for r in GL_SKIP_REASONS):
            report.outcome = "failed"
            report.longrepr = f"DBHL_REQUIRE_GL=1 but the test would skip: {reason}"
    return report


@pytest.fixture(scope="module")
def model() -> mujoco.MjModel:
    """The H1-2 on a flat floor, keyframe `home`."""
    from dbhl.scene import build_scene

    return build_scene()


def feet_collide(m: mujoco.MjModel) -> bool:
    """Whether the left foot's geom collides with the right foot's (leg collision on)."""
    left, right = m.geom("left_foot").id, m.geom("right_foot").id
    return bool(m.geom_contype[left] & m.geom_conaffinity[right])


def home_state(model: mujoco.MjModel, n: int) -> tuple[torch.Tensor, ...]:
    """(qpos, qvel, ctrl) of the `home` keyframe for n worlds, as the backend takes them."""
    from dbhl.scene import HOME_KEY

    key = model.key(HOME_KEY).id
    return (torch.tensor(model.key_qpos[key]).repeat(n, 1),
            torch.zeros(n, model.nv, dtype=torch.float64),
            torch.tensor(model.key_ctrl[key]).repeat(n, 1))


# One slide joint driven by a motor (force = the delayed ctrl), no gravity: the ctrl a backend
# applied is read back from actuator_force.
_DELAY_PROBE_XML = """<mujoco><option timestep="0.005" gravity="0 0 0"/><worldbody><body>
<joint name="slide" type="slide" axis="1 0 0"/><geom size="0.1" mass="1"/></body></worldbody>
<actuator><motor joint="slide" nsample="6" delay="0"/></actuator></mujoco>"""


def applied_delays(make_backend_for, substeps: int, start_times: tuple[float, ...]
                   ) -> dict[float, set[int]]:
    """The delays (in physics steps) a backend applied over 100 steps started at each time, with
    actuator_delay set by `actuator_delay_value(substeps)`: ctrl = the step's index, so the
    applied force tells how many steps back the ctrl came from."""
    from dbhl.sim.backend import actuator_delay_value

    model = mujoco.MjModel.from_xml_string(_DELAY_PROBE_XML)
    backend = make_backend_for(model)
    backend.model_field("actuator_delay")[:] = actuator_delay_value(
        torch.tensor([[substeps]]), model.opt.timestep).to(backend.dtype)
    lags = {}
    for t0 in start_times:
        zero = torch.zeros(1, 1)
        backend.reset(torch.arange(1), zero, zero, zero)
        backend.data_field("time")[:] = t0
        seen = set()
        for step in range(120):
            backend.ctrl[:] = float(step)
            backend.step(1)
            if step >= 20:  # the history holds only ctrl set since the reset
                seen.add(round(step - float(backend.data_field("actuator_force")[0, 0])))
        lags[t0] = seen
    return lags

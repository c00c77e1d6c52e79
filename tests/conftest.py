import os

import mujoco
import pytest
import torch

# Tests must not depend on the machine's core count or render windows.
os.environ.setdefault("MPLBACKEND", "Agg")


@pytest.fixture(scope="module")
def model() -> mujoco.MjModel:
    """The H1-2 on a flat floor, keyframe `home`."""
    from dbhl.scene import build_scene

    return build_scene()


def home_state(model: mujoco.MjModel, n: int) -> tuple[torch.Tensor, ...]:
    """(qpos, qvel, ctrl) of the `home` keyframe for n worlds, as the backend takes them."""
    from dbhl.scene import HOME_KEY

    key = model.key(HOME_KEY).id
    return (torch.tensor(model.key_qpos[key]).repeat(n, 1),
            torch.zeros(n, model.nv, dtype=torch.float64),
            torch.tensor(model.key_ctrl[key]).repeat(n, 1))

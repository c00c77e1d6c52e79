"""A simulated robot model's PD gains against an exported policy's contract."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from dbhl.errors import DbhlError

if TYPE_CHECKING:
    import mujoco

    from dbhl.runtime.policy import OnnxPolicy


def check_gains(model: mujoco.MjModel, policy: OnnxPolicy) -> None:
    """The model's position actuators must carry the contract's PD gains (kp, kd): one
    actuator per contract joint (else this raises), gains that differ set to the contract's."""
    kp = model.actuator_gainprm[:, 0]
    kd = -model.actuator_biasprm[:, 2]
    if len(kp) != len(policy.kp):
        raise DbhlError(f"the robot model has {len(kp)} actuators; the policy contract has "
                        f"{len(policy.kp)} joints")
    if not (np.allclose(kp, policy.kp) and np.allclose(kd, policy.kd)):
        model.actuator_gainprm[:, 0] = policy.kp
        model.actuator_biasprm[:, 1] = -policy.kp
        model.actuator_biasprm[:, 2] = -policy.kd

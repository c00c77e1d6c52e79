"""The policy's observation from what a robot measures, built from the contract alone.

Inputs per control step (batched over N robots, numpy): motor positions and velocities in the
contract's motor order, the torso IMU's orientation quaternion (w, x, y, z; world) and gyroscope
(IMU frame), the velocity command, the last action sent. That is what `rt/lowstate` carries, so
the evaluator and the deployment controller use this one class.

The training task observes pelvis-frame quantities; the H1-2's IMU sits on the torso, behind the
waist yaw joint. The pelvis orientation and angular velocity are recovered through that joint
with the frames the contract's `imu` entry gives (pelvis <- torso at q = 0, the joint axis,
torso <- IMU site; a contract without it is an error unless `imu_at_pelvis` is given):

    R_pelvis = R_imu S^T J(q)^T B^T,   w_pelvis = B J(q) (S w_imu - a dq)

Each term is clipped (raw units) then scaled, as the task does; histories are oldest first and a
robot's first observation after `reset` fills its whole history (the task's rule). No noise.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from dbhl.errors import DbhlError
from dbhl.runtime.contract import check_joints
from dbhl.runtime.frames import axis_angle_matrix, quat_to_matrix, yaw_of_matrix

# the terms a robot can measure (a privileged critic term is never in an actor's contract)
MEASURABLE = ("command", "joint_pos", "joint_vel", "base_ang_vel", "projected_gravity",
              "last_action", "gait_phase")
IMU_KEYS = ("torso_in_pelvis", "site_in_torso", "waist_joint", "waist_axis")


class Observer:
    """Batched observation builder for the actor groups of a policy contract."""

    def __init__(self, contract: dict[str, Any], num_envs: int = 1, *,
                 imu_at_pelvis: bool = False) -> None:
        if num_envs < 1:
            raise DbhlError(f"num_envs={num_envs} is out of range; allowed: >= 1")
        self.contract, self.num_envs = contract, num_envs
        motors = check_joints(contract)
        self.num_motors = len(motors)
        self.default = np.array([j["default_angle"] for j in contract["joints"]])
        self.obs_ids = np.array([motors.index(n) for n in contract["observed_joints"]])
        self.action_ids = np.array([motors.index(n) for n in contract["actions"]["joints"]])
        observed = list(contract["observed_joints"])
        self.action_slots = np.array([observed.index(n) for n in contract["actions"]["joints"]])
        self.num_actions = len(self.action_ids)
        self.terms, base = [], 0  # (term, offset of its group in the ONNX input)
        for g in contract["onnx"]["groups"]:
            layout = contract["observations"][g]
            self.terms += [(t, base) for t in layout]
            base += max(t["stop"] for t in layout)
        unknown = [t["name"] for t, _ in self.terms if t["name"] not in MEASURABLE]
        if unknown:
            raise DbhlError(f"the policy observes {unknown}, which a robot does not measure; "
                            f"allowed: {', '.join(MEASURABLE)}")
        self.dim = base
        if self.dim != contract["onnx"]["input_size"]:
            raise DbhlError(f"the observation layout has {self.dim} entries but the ONNX input "
                            f"has {contract['onnx']['input_size']}")
        self._imu_frames(contract, motors, imu_at_pelvis)
        cmd = contract.get("commands", {})
        self.heading_gain = float(cmd.get("heading_gain", 0.5))
        self.max_yaw_rate = float(cmd.get("max_yaw_rate", 1.0))
        self.clock = contract.get("clock")
        self.dt = float(contract["control_dt"])
        self._hist = [np.zeros((num_envs, t["history"], t["dim"])) for t, _ in self.terms]
        self._pending = np.ones(num_envs, dtype=bool)
        self.steps = np.zeros(num_envs, dtype=np.int64)  # control steps since reset

    def _imu_frames(self, contract: dict[str, Any], motors: list[str],
                    imu_at_pelvis: bool) -> None:
        """The contract's `imu` entry (where the IMU sits), complete, or an error. Without the
        entry only an explicit `imu_at_pelvis` reads the IMU as the pelvis's (identity frames,
        no waist): on an H1-2, whose IMU is on the torso, that is wrong."""
        imu = contract.get("imu")
        if imu is None:
            if not imu_at_pelvis:
                raise DbhlError("the policy contract has no 'imu' entry (where the IMU sits "
                                "relative to the pelvis): re-export the policy, or pass "
                                "imu_at_pelvis (dbhl deploy --imu-at-pelvis) if the IMU "
                                "readings are the pelvis's own")
            self.B = self.S = np.eye(3)
            self.axis, self.waist_id = np.array([0.0, 0.0, 1.0]), None
            return
        if imu_at_pelvis:
            raise DbhlError("imu_at_pelvis (--imu-at-pelvis) is for a contract without an "
                            "'imu' entry; this one says where its IMU sits")
        missing = [k for k in IMU_KEYS if k not in imu]
        if missing:
            raise DbhlError(f"the policy contract's 'imu' entry lacks {', '.join(missing)}; "
                            f"allowed: an entry with {', '.join(IMU_KEYS)}")
        for key in ("torso_in_pelvis", "site_in_torso"):
            quat = np.asarray(imu[key], dtype=np.float64)
            if quat.shape != (4,) or not abs(np.linalg.norm(quat) - 1.0) < 1e-3:
                raise DbhlError(f"the policy contract's imu.{key} {imu[key]} is not a unit "
                                f"quaternion (w, x, y, z)")
        self.B = quat_to_matrix(np.array(imu["torso_in_pelvis"], dtype=np.float64))
        self.S = quat_to_matrix(np.array(imu["site_in_torso"], dtype=np.float64))
        self.axis = np.asarray(imu["waist_axis"], dtype=np.float64)
        if self.axis.shape != (3,) or not abs(np.linalg.norm(self.axis) - 1.0) < 1e-3:
            raise DbhlError(f"the policy contract's imu.waist_axis {imu['waist_axis']} is not "
                            f"a unit vector")
        if imu["waist_joint"] not in motors:
            raise DbhlError(f"the policy contract's imu.waist_joint {imu['waist_joint']!r} is "
                            f"not one of its joints")
        self.waist_id = motors.index(imu["waist_joint"])

    def reset(self, ids: np.ndarray | None = None) -> None:
        """Forget the history of robots `ids` (all if None); their next observation fills it."""
        sel = slice(None) if ids is None else np.asarray(ids)
        self._pending[sel] = True
        self.steps[sel] = 0

    # ------------------------------------------------------------------ pelvis frame
    def pelvis_state(self, imu_quat: np.ndarray, imu_gyro: np.ndarray, q: np.ndarray,
                     dq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(R_pelvis (N, 3, 3) world, angular velocity (N, 3) pelvis frame) from the torso IMU."""
        r_imu = quat_to_matrix(imu_quat)
        if self.waist_id is None:
            j = np.broadcast_to(np.eye(3), r_imu.shape)
            wdot = np.zeros(len(q))
        else:
            j = axis_angle_matrix(self.axis, q[:, self.waist_id])
            wdot = dq[:, self.waist_id]
        bj = self.B @ j
        r_pelvis = r_imu @ self.S.T @ np.swapaxes(bj, -1, -2)
        w_torso = imu_gyro @ self.S.T - wdot[:, None] * self.axis
        w_pelvis = np.einsum("nij,nj->ni", bj, w_torso)
        return r_pelvis, w_pelvis

    def heading_command(self, speed: np.ndarray, r_pelvis: np.ndarray,
                        lateral: np.ndarray | None = None, heading: float = 0.0) -> np.ndarray:
        """[v_x, v_y, yaw rate] with the task's rule: yaw rate = clip(gain * wrap(heading -
        yaw)); the task's heading is the +x axis (0)."""
        yaw = yaw_of_matrix(r_pelvis)
        err = np.remainder(heading - yaw + math.pi, 2 * math.pi) - math.pi
        wz = np.clip(self.heading_gain * err, -self.max_yaw_rate, self.max_yaw_rate)
        vy = np.zeros_like(wz) if lateral is None else lateral
        return np.stack([np.broadcast_to(speed, wz.shape), vy, wz], axis=-1)

    # ------------------------------------------------------------------ observation
    def raw_terms(self, q: np.ndarray, dq: np.ndarray, imu_quat: np.ndarray,
                  imu_gyro: np.ndarray, command: np.ndarray, last_action: np.ndarray
                  ) -> dict[str, np.ndarray]:
        r_pelvis, w_pelvis = self.pelvis_state(imu_quat, imu_gyro, q, dq)
        last = np.zeros((len(q), len(self.obs_ids)))
        last[:, self.action_slots] = last_action
        raw = {
            "command": command,
            "joint_pos": q[:, self.obs_ids] - self.default[self.obs_ids],
            "joint_vel": dq[:, self.obs_ids],
            "base_ang_vel": w_pelvis,
            "projected_gravity": -r_pelvis[:, 2, :],  # world -z in the pelvis frame
            "last_action": last,
        }
        if self.clock is not None:
            t = self.steps * self.dt
            left = np.remainder(t, self.clock["period"]) / self.clock["period"]
            raw["gait_phase"] = np.stack([np.sin(2 * math.pi * left),
                                          np.cos(2 * math.pi * left)], axis=-1)
        return raw

    def observe(self, q: np.ndarray, dq: np.ndarray, imu_quat: np.ndarray,
                imu_gyro: np.ndarray, command: np.ndarray, last_action: np.ndarray
                ) -> np.ndarray:
        """(N, input_size) float32 observation; pushes every term's history. Call once per
        control step: a robot's clock (the gait phase's time) is 0 at its first observation
        after a reset and advances one control dt per call after that."""
        n = self.num_envs
        for name, x, width in (("q", q, self.num_motors), ("dq", dq, self.num_motors),
                               ("imu_quat", imu_quat, 4), ("imu_gyro", imu_gyro, 3),
                               ("command", command, 3), ("last_action", last_action,
                                                         self.num_actions)):
            if np.shape(x) != (n, width):
                raise DbhlError(f"{name} has shape {np.shape(x)}; allowed: ({n}, {width})")
        self.steps[~self._pending] += 1
        raw = self.raw_terms(*(np.asarray(a, dtype=np.float64) for a in
                               (q, dq, imu_quat, imu_gyro, command, last_action)))
        out = np.empty((n, self.dim), dtype=np.float32)
        fill = self._pending
        for (term, base), hist in zip(self.terms, self._hist, strict=True):
            x = raw[term["name"]]
            if term.get("clip") is not None:
                x = np.clip(x, *term["clip"])
            x = x * np.asarray(term["scale"])
            hist[:, :-1] = hist[:, 1:]
            hist[:, -1] = x
            if fill.any():
                hist[fill] = x[fill, None, :]
            out[:, base + term["start"]:base + term["stop"]] = hist.reshape(n, -1)
        self._pending[:] = False
        return out

"""An exported policy ready to run: ONNX inference, the contract's action rule, the observer."""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from dbhl.errors import DbhlError
from dbhl.runtime.contract import check_joints, load_policy
from dbhl.runtime.observer import Observer


class OnnxPolicy:
    """`policy.onnx` + `policy.json`: observations -> actions -> PD targets in motor order."""

    def __init__(self, path: str | os.PathLike, *, unverified: bool = False,
                 imu_at_pelvis: bool = False) -> None:
        """`unverified`: accept an ONNX file without its contract's copy (load_policy);
        `imu_at_pelvis`: a contract without an `imu` entry, its IMU read as the pelvis's
        (Observer). Both are loud opt-ins for hand-made contracts."""
        self.session, self.contract = load_policy(path, unverified=unverified)
        self.imu_at_pelvis = imu_at_pelvis
        c = self.contract
        self.input_name = self.session.get_inputs()[0].name
        motors = check_joints(c)
        self.motor_names = motors
        self.default = np.array([j["default_angle"] for j in c["joints"]])
        self.kp = np.array([j["kp"] for j in c["joints"]])
        self.kd = np.array([j["kd"] for j in c["joints"]])
        self.effort_limit = np.array([j["effort_limit"] for j in c["joints"]])
        self.action_ids = np.array([motors.index(n) for n in c["actions"]["joints"]])
        self.scale = float(c["actions"]["scale"])
        self.clip = float(c["actions"]["clip"])
        self.num_actions = len(self.action_ids)
        self.control_dt = float(c["control_dt"])

    def observer(self, num_envs: int = 1) -> Observer:
        return Observer(self.contract, num_envs, imu_at_pelvis=self.imu_at_pelvis)

    def act(self, obs: np.ndarray) -> np.ndarray:
        """(N, input_size) -> (N, num_actions) actions, clipped as the task clips them."""
        obs = np.asarray(obs, dtype=np.float32)
        want = self.contract["onnx"]["input_size"]
        if obs.ndim != 2 or obs.shape[1] != want:
            raise DbhlError(f"observations have shape {obs.shape}; allowed: (N, {want})")
        out = self.session.run(None, {self.input_name: obs})[0]
        return np.clip(out, -self.clip, self.clip)

    def targets(self, actions: np.ndarray) -> np.ndarray:
        """PD position targets (N, motors): default + scale * action on the action joints, the
        default angle elsewhere (wrists, and the upper body of a legs-only policy)."""
        targets = np.repeat(self.default[None], len(actions), axis=0)
        targets[:, self.action_ids] += self.scale * actions
        return targets

    def describe(self) -> dict[str, Any]:
        c = self.contract
        return {"task": c.get("task"), "source": c.get("source", {}),
                "inputs": c["onnx"]["input_size"], "actions": self.num_actions}

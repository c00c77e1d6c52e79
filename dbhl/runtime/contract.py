"""Reading an exported policy: `policy.json` (the contract) and `policy.onnx`, checked against each
other, and the conventions every contract states (`contract_conventions`). No torch here: a
deployment needs numpy and onnxruntime only.

Contract versions: 1 (format "dbhl-policy/1"): the layout, joints, gains, commands and IMU
frames; 2 (format "dbhl-policy/2", "version": 2): also "conventions", the rules an
implementation outside dbhl needs (the PD law, the trained action delay, the command's frame,
the quaternion order, histories at a reset, the first last action, the heading's yaw, the
pelvis frame from the torso IMU, which noise is training only). Both load; version 1's rules
are version 2's (the same code wrote them, without stating them).
"""

from __future__ import annotations

import json
import math
import os
import sys
from pathlib import Path
from typing import Any

from dbhl.errors import DbhlError

CONTRACT_VERSION = 2
POLICY_FORMAT = f"dbhl-policy/{CONTRACT_VERSION}"
READABLE_FORMATS = ("dbhl-policy/1", POLICY_FORMAT)
ONNX_FILE = "policy.onnx"
CONTRACT_FILE = "policy.json"
METADATA_KEY = "dbhl_contract"
INPUT_NAME = "obs"
OUTPUT_NAME = "actions"


def load_contract(path: str | os.PathLike) -> dict[str, Any]:
    """Read and check a policy.json (or the one in a policy directory)."""
    path = Path(path)
    if path.is_dir():
        path = path / CONTRACT_FILE
    if not path.is_file():
        raise DbhlError(f"no policy contract at {str(path)!r} (expected {CONTRACT_FILE} beside "
                        f"{ONNX_FILE})")
    try:
        contract = json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise DbhlError(f"{str(path)!r} is not valid JSON ({err})") from err
    if not isinstance(contract, dict) or contract.get("format") not in READABLE_FORMATS:
        got = contract.get("format") if isinstance(contract, dict) else type(contract).__name__
        raise DbhlError(f"{str(path)!r} has format {got!r}; allowed: "
                        f"{', '.join(READABLE_FORMATS)}")
    version = int(contract["format"].rsplit("/", 1)[1])
    if contract.get("version", 1) != version:
        raise DbhlError(f"{str(path)!r} has version {contract.get('version')!r} but format "
                        f"{contract['format']!r}; allowed: version {version}")
    for key in ("actions", "joints", "observations", "onnx", "control_dt"):
        if key not in contract:
            raise DbhlError(f"{str(path)!r} lacks the contract field {key!r}")
    return contract


def load_policy(path: str | os.PathLike, *, unverified: bool = False
                ) -> tuple[Any, dict[str, Any]]:
    """(onnxruntime session, contract) from a policy directory, policy.onnx or policy.json;
    checks that the ONNX file and the contract belong together: the ONNX file carries a copy of
    its contract (metadata `dbhl_contract`, written by `dbhl export`), which policy.json must
    equal. An ONNX file without that copy is an error; `unverified=True` runs it anyway with
    policy.json unchecked (a warning on stderr)."""
    import onnxruntime as ort

    path = Path(path)
    if not path.exists():
        raise DbhlError(f"policy {str(path)!r} does not exist (give a directory with "
                        f"{ONNX_FILE} + {CONTRACT_FILE}, or one of them)")
    folder = path if path.is_dir() else path.parent
    contract = load_contract(folder / CONTRACT_FILE)
    onnx_path = folder / contract["onnx"].get("file", ONNX_FILE)
    if path.suffix == ".onnx":
        onnx_path = path
    if not onnx_path.is_file():
        raise DbhlError(f"no ONNX policy at {str(onnx_path)!r}")
    try:
        session = ort.InferenceSession(str(onnx_path), providers=["CPUExecutionProvider"])
    except Exception as err:  # onnxruntime raises its own exception types
        raise DbhlError(f"{str(onnx_path)!r} is not a loadable ONNX model ({err})") from err
    inputs, outputs = session.get_inputs(), session.get_outputs()
    want_in, want_out = contract["onnx"]["input_size"], contract["onnx"]["output_size"]
    got_in, got_out = inputs[0].shape[-1], outputs[0].shape[-1]
    if len(inputs) != 1 or got_in != want_in:
        raise DbhlError(f"{onnx_path.name} takes {got_in} observations but {CONTRACT_FILE} says "
                        f"{want_in}")
    if got_out != want_out:
        raise DbhlError(f"{onnx_path.name} gives {got_out} actions but {CONTRACT_FILE} says "
                        f"{want_out}")
    embedded = session.get_modelmeta().custom_metadata_map.get(METADATA_KEY)
    if embedded is None:
        if not unverified:
            raise DbhlError(f"{str(onnx_path)!r} carries no copy of its contract (ONNX metadata "
                            f"{METADATA_KEY!r}), so {CONTRACT_FILE} cannot be checked against "
                            f"it: export the policy with `dbhl export`, or run it unchecked "
                            f"with `dbhl deploy --unverified-contract`")
        print(f"dbhl: WARNING: {CONTRACT_FILE} is NOT checked against {onnx_path.name} (the ONNX "
              f"file carries no copy of its contract): a wrong {CONTRACT_FILE} goes unnoticed",
              file=sys.stderr)
    elif json.loads(embedded) != contract:
        raise DbhlError(f"{CONTRACT_FILE} in {str(folder)!r} is not the contract exported with "
                        f"{onnx_path.name}")
    return session, contract


def check_joints(contract: dict[str, Any]) -> list[str]:
    """The contract's motor names; every action and observed joint must be one of them."""
    motors = [j["name"] for j in contract["joints"]]
    if len(set(motors)) != len(motors):
        raise DbhlError("the policy contract lists a joint twice in 'joints'")
    for what, names in (("actions.joints", contract["actions"]["joints"]),
                        ("observed_joints", contract.get("observed_joints", []))):
        unknown = [n for n in names if n not in motors]
        if unknown:
            raise DbhlError(f"the policy contract's {what} names {', '.join(unknown)}, not in "
                            f"its {len(motors)} joints")
    return motors


def _delay_physics_steps(delay_ms: float, physics_dt: float) -> int:
    """The training delay's whole physics steps: nearest, halves up (the randomizer's rule)."""
    return math.floor(delay_ms / 1e3 / physics_dt + 0.5 + 1e-9)


def contract_conventions(cfg: Any) -> dict[str, Any]:
    """{"version", "conventions"} of a task's contract, from its TaskConfig `cfg`: what the
    training task did, stated so that an implementation outside dbhl (a robot's controller)
    needs no guess. dbhl's own readers (dbhl.runtime.observer, dbhl.deploy) follow them."""
    rnd, dt = cfg.randomization, float(cfg.sim.timestep)
    delay = rnd.action_delay
    delay_ms = [float(v) for v in delay.delay_ms] if delay.enabled else [0.0, 0.0]
    return {"version": CONTRACT_VERSION, "conventions": {
        "pd_law": {
            "torque": "clip(kp * (target - q) - kd * dq, -effort_limit, effort_limit)",
            "target_velocity": 0.0,
            "feedforward_torque": 0.0,
            "held": "zero-order, for the control step (substeps physics steps)",
            "gains": "joints[].kp, kd: nominal; training drew a factor per motor and episode",
            "training_kp_factor": list(rnd.kp.scale) if rnd.kp.enabled else [1.0, 1.0],
            "training_kd_factor": list(rnd.kd.scale) if rnd.kd.enabled else [1.0, 1.0],
            "training_torque_disturbance": bool(rnd.torque_rfi.enabled),
        },
        "action_delay": {
            "delay_ms": delay_ms,
            "drawn": "uniform per episode, in training",
            "physics_steps": [_delay_physics_steps(v, dt) for v in delay_ms],
            "rounding": "whole physics steps, nearest: floor(delay / physics_dt + 1/2)",
            "during_the_delay": "each motor keeps the previous control step's target",
        },
        "command_frame": {
            "v_x, v_y": "pelvis heading (yaw) frame: the pelvis's world velocity rotated by "
                        "-yaw about the vertical; x forward, y left (m/s)",
            "w_z": "yaw rate about the vertical (rad/s); training set it by the heading rule "
                   "(commands.yaw_rate)",
        },
        "quaternion_order": ["w", "x", "y", "z"],
        "quaternion_frame": "IMU site -> world: the IMU's orientation in a world frame with z up",
        "gyroscope_frame": "IMU site frame (rad/s)",
        "history_at_reset": "every step of a term's history holds the first observation after "
                            "a reset (no zeros, no value of the previous episode); then oldest "
                            "first, one step per control step",
        "last_action": {
            "value": "the previous policy output clipped to +-actions.clip (before the scale "
                     "and before any training noise)",
            "at_the_first_step": "zeros",
        },
        "heading_yaw": "yaw of the pelvis's x axis projected on the ground, in the IMU's world "
                       "frame (R_pelvis below); the heading rule steers it to 0",
        "pelvis_from_imu": {
            "R_pelvis": "R_imu S^T J(q_waist)^T B^T",
            "w_pelvis": "B J(q_waist) (S w_imu - dq_waist a)",
            "where": "R_imu: the IMU quaternion as a matrix; S: imu.site_in_torso; B: "
                     "imu.torso_in_pelvis (quaternions w first); a: imu.waist_axis; J(q): the "
                     "rotation by q about a; q_waist, dq_waist: imu.waist_joint's angle and "
                     "velocity",
        },
        "observation_noise": "training only: observations[].noise is the half-width of uniform "
                             "noise added in raw units before clip and scale, in training; an "
                             "evaluation or a deployment adds none",
        "action_noise": {"training_only": True,
                         "sigma": float(rnd.action_noise.sigma) if rnd.action_noise.enabled
                         else 0.0,
                         "rule": "a (1 + sigma * N(0, 1)), after the clip"},
    }}

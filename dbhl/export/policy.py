"""The exported policy: `policy.onnx` (the deterministic actor, its observation normalizer
inside) and `policy.json` beside it, the contract a deployment or the evaluator needs without
the training code.

policy.json (format "dbhl-policy/1"):
    task, robot, control_dt, physics_dt, substeps     the training task's timing
    actions     joints (action order), scale, clip, target rule
    joints      every motor (Unitree order): name, default_angle, kp, kd, effort_limit
    observed_joints, commands (ranges, heading rule)
    observations  per group: the terms' names, slices, scales, noise, history length and order
    onnx        file, input name/size, output name/size, the observation groups it reads
    source      the run, iteration, env steps and checkpoint it came from

The contract is also stored in the ONNX file's metadata (`dbhl_contract`), so a policy.json that
was swapped for another one is detected.
"""

from __future__ import annotations

import json
import os
import warnings
from pathlib import Path
from typing import Any

import torch

from dbhl.errors import DbhlError
from dbhl.files import atomic_path, write_json
from dbhl.runtime.contract import (
    CONTRACT_FILE,
    INPUT_NAME,
    METADATA_KEY,
    ONNX_FILE,
    OUTPUT_NAME,
    POLICY_FORMAT,
)


def policy_contract(env: Any, *, input_size: int, output_size: int, groups: list[str],
                    source: dict[str, Any] | None = None) -> dict[str, Any]:
    """The env's deployment contract plus what the ONNX file expects."""
    contract = {"format": POLICY_FORMAT, **env.contract()}
    contract["onnx"] = {"file": ONNX_FILE, "input": INPUT_NAME, "input_size": int(input_size),
                        "output": OUTPUT_NAME, "output_size": int(output_size),
                        "groups": list(groups)}
    contract["source"] = dict(source or {})
    return contract


def export_policy(actor: Any, env: Any, out_dir: str | os.PathLike, *,
                  source: dict[str, Any] | None = None) -> tuple[Path, Path]:
    """Write `policy.onnx` and `policy.json` for an rsl-rl MLPModel actor into `out_dir`."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    module = actor.as_onnx(verbose=False).to("cpu").eval()
    groups = list(getattr(actor, "obs_groups", None) or ["policy"])
    contract = policy_contract(env, input_size=module.input_size,
                               output_size=int(env.num_actions), groups=groups, source=source)
    expected = sum(_group_size(contract, g) for g in groups)
    if expected != module.input_size:
        raise DbhlError(f"the actor reads {module.input_size} observations but the layout of "
                        f"{groups} has {expected}")
    onnx_path, json_path = out / ONNX_FILE, out / CONTRACT_FILE
    _write_onnx(module, contract, onnx_path)
    write_json(json_path, contract)
    return onnx_path, json_path


def _group_size(contract: dict[str, Any], group: str) -> int:
    layout = contract["observations"].get(group)
    if layout is None:
        raise DbhlError(f"the contract has no observation group {group!r}")
    return max(term["stop"] for term in layout)


def _write_onnx(module: torch.nn.Module, contract: dict[str, Any], path: Path) -> None:
    import onnx

    with atomic_path(path) as tmp:
        # the TorchScript exporter: fast, and needs no onnxscript; torch 2.13 warns that it is
        # deprecated in favour of torch.export's (dynamo=True), which takes seconds per export
        with torch.no_grad(), warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            torch.onnx.export(module, (torch.zeros(1, module.input_size),), tmp,
                              input_names=[INPUT_NAME], output_names=[OUTPUT_NAME],
                              dynamic_axes={INPUT_NAME: {0: "batch"}, OUTPUT_NAME: {0: "batch"}},
                              opset_version=18, dynamo=False)
        model = onnx.load(tmp)
        entry = model.metadata_props.add()
        entry.key, entry.value = METADATA_KEY, json.dumps(contract, sort_keys=True)
        onnx.save(model, tmp)

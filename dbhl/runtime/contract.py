"""Reading an exported policy: `policy.json` (the contract) and `policy.onnx`, checked against each
other. No torch here: a deployment needs numpy and onnxruntime only."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from dbhl.errors import DbhlError

POLICY_FORMAT = "dbhl-policy/1"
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
    if not isinstance(contract, dict) or contract.get("format") != POLICY_FORMAT:
        got = contract.get("format") if isinstance(contract, dict) else type(contract).__name__
        raise DbhlError(f"{str(path)!r} has format {got!r}; allowed: {POLICY_FORMAT}")
    for key in ("actions", "joints", "observations", "onnx", "control_dt"):
        if key not in contract:
            raise DbhlError(f"{str(path)!r} lacks the contract field {key!r}")
    return contract


def load_policy(path: str | os.PathLike) -> tuple[Any, dict[str, Any]]:
    """(onnxruntime session, contract) from a policy directory, policy.onnx or policy.json;
    checks that the ONNX file and the contract belong together."""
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
    if embedded is not None and json.loads(embedded) != contract:
        raise DbhlError(f"{CONTRACT_FILE} in {str(folder)!r} is not the contract exported with "
                        f"{onnx_path.name}")
    return session, contract

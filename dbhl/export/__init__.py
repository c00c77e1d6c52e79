"""Export: a trained actor as `policy.onnx` + `policy.json` (its contract)."""

from dbhl.export.policy import export_policy, policy_contract
from dbhl.runtime.contract import (
    CONTRACT_FILE,
    ONNX_FILE,
    POLICY_FORMAT,
    load_contract,
    load_policy,
)

__all__ = ["CONTRACT_FILE", "ONNX_FILE", "POLICY_FORMAT", "export_policy", "load_contract",
           "load_policy", "policy_contract"]

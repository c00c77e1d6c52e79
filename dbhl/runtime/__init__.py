"""Running an exported policy without the training code: the contract, the observation builder
from robot readings, ONNX inference. Shared by the evaluator and the deployment controller."""

from dbhl.runtime.contract import load_contract, load_policy
from dbhl.runtime.observer import Observer
from dbhl.runtime.policy import OnnxPolicy

__all__ = ["Observer", "OnnxPolicy", "load_contract", "load_policy"]

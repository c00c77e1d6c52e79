"""The paper's experiments (Table I, the ablations) as resumable stages of train + evaluate."""

from dbhl.experiments.plan import ABLATIONS, EXPERIMENTS, Arm, experiment_arms
from dbhl.experiments.runner import ExperimentConfig, quick_config, run_experiment

__all__ = ["ABLATIONS", "EXPERIMENTS", "Arm", "ExperimentConfig", "experiment_arms",
           "quick_config", "run_experiment"]

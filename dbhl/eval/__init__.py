"""Sim-to-sim evaluation of exported policies: the paper's Table I settings, the push test."""

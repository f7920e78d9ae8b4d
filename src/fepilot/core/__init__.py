"""The model-agnostic math of Lemma 1 and Problem 1: the free-energy integrated policy."""

from fepilot.core.gaussian import gauss_hermite_expectation, kl_gaussian, kl_isotropic
from fepilot.core.loss import LossTerms, combined_loss, expected_state_cost
from fepilot.core.policy import IntegratedPolicy, free_energy, integrated_policy
from fepilot.core.sampling import argmax_index, sample_index

__all__ = [
    "IntegratedPolicy",
    "LossTerms",
    "argmax_index",
    "combined_loss",
    "expected_state_cost",
    "free_energy",
    "gauss_hermite_expectation",
    "integrated_policy",
    "kl_gaussian",
    "kl_isotropic",
    "sample_index",
]

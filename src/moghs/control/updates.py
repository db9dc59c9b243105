"""Update rules: how one update turns sampled parameters and their returns into the plan.

Each rule sees the batch of sampled parameters [n, dof, P] and their discounted
returns [n] (blown-up or stalled samples already at −inf) and returns the new
nominal parameters, or None to keep the current plan, which every rule does when
every sample blew up. Ties go to the lower sample index, so a rule that keeps the
nominal as sample 0 keeps the plan when nothing beats it.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np

from .config import PlannerConfig


class UpdateRule(ABC):
    keeps_nominal: bool = False  # whether the samples must include the unperturbed nominal

    @abstractmethod
    def choose(self, params: np.ndarray, returns: np.ndarray) -> np.ndarray | None:
        """New nominal parameters [dof, P] from params [n, dof, P] and returns [n]."""


class MPPIUpdate(UpdateRule):
    """The softmax-weighted mean, w = exp(κ(R − max R)) (spec evaluation.md §6.3): with
    returns tens of units apart and κ = 1, almost an argmax, but a smooth one."""

    def __init__(self, kappa: float):
        self.kappa = kappa

    def choose(self, params, returns):
        best = returns.max()
        if not np.isfinite(best):
            return None
        weights = np.exp(self.kappa * (returns - best))
        return np.tensordot(weights, params, axes=1) / weights.sum()


class PredictiveSampling(UpdateRule):
    """The best sample (mujoco_mpc's predictive sampling). The nominal is sample 0, so the
    new plan's predicted return is never below keeping the current plan."""

    keeps_nominal = True

    def choose(self, params, returns):
        best = int(np.argmax(returns))  # the first of equal returns: the nominal on a tie
        if not np.isfinite(returns[best]):
            return None
        return params[best].copy()


class CrossEntropy(UpdateRule):
    """The mean of the ``elites`` best samples (the cross-entropy method's mean update).
    Samples that blew up are never elites: with fewer finite samples than ``elites``,
    the mean is over the finite ones."""

    def __init__(self, elites: int):
        self.elites = elites

    def choose(self, params, returns):
        order = np.argsort(-returns, kind="stable")[:self.elites]
        order = order[np.isfinite(returns[order])]
        if len(order) == 0:
            return None
        return params[order].mean(axis=0)


def make_update_rule(config: PlannerConfig) -> UpdateRule:
    """The rule ``config.sampler`` names."""
    if config.sampler == "mppi":
        return MPPIUpdate(config.kappa)
    if config.sampler == "ps":
        return PredictiveSampling()
    if config.sampler == "cem":
        return CrossEntropy(config.elites)
    raise ValueError(f"unknown sampler {config.sampler!r}")  # PlannerConfig refuses these

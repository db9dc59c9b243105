"""How a plan is parameterised and sampled: one input per control step, or knots.

A parameterisation holds the nominal plan's parameters, draws a batch of
perturbed parameters around it, turns parameters into one input per control
step, and shifts the plan by one control step when the first input is applied.
The update rules (``moghs.control.updates``) only combine parameter arrays, so
every rule works with every parameterisation.

- :class:`StepInputs` (``knots`` 0): the parameters are the H inputs themselves,
  sampled by RoboGrammar's DefaultInputSampler (:class:`Sampler`, spec
  evaluation.md §6.2), whose even samples replay recent motion from the history
  of applied inputs; the shift appends a zero input (§6.4). This is the original.
- :class:`KnotInputs` (``knots`` N ≥ 2): N knots per joint through which a spline
  (``moghs.control.interpolation``) gives the H inputs; samples are the nominal
  knots plus white Gaussian noise per knot entry, sample 0 unperturbed; between updates
  the spline runs as it stands, and the next update samples around the spline re-sampled
  at the shifted knot times, holding its last value (mujoco_mpc).
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np

from .config import PlannerConfig
from .interpolation import KnotSpline

# 5-tap low-pass FIR applied to the sampling noise (§6.2 step 3)
NOISE_FILTER = np.array([0.10422766377112629, 0.3239870556899027, 0.3658903830367387,
                         0.3239870556899027, 0.10422766377112629])


def spread_stds(std: float, spread: float, m: int) -> np.ndarray:
    """m noise levels log-uniform from std / spread to std · spread (all std when spread
    is 1). Tasks want different step sizes (a walker's plan is best refined with small
    steps, a spin needs large ones); one update with a range of them serves both."""
    if spread == 1.0 or m < 2:
        return np.full(m, std)
    return std * spread ** np.linspace(-1.0, 1.0, m)


class Sampler:
    """RoboGrammar's DefaultInputSampler: half the samples replay recent motion.

    ``warm_start_spread`` > 1 (not the original) spreads the warm-start samples' noise
    over a range around ``warm_start_std`` (:func:`spread_stds`)."""

    def __init__(self, dof: int, horizon: int, history_std: float, warm_start_std: float,
                 warm_start_spread: float = 1.0):
        self.dof, self.horizon = dof, horizon
        self.history_std, self.warm_start_std = history_std, warm_start_std
        self.warm_start_spread = warm_start_spread
        self._t = (np.arange(horizon) + 1.0) / horizon

    def sample(self, plan: np.ndarray, history: np.ndarray, n: int,
               rng: np.random.Generator) -> np.ndarray:
        """Input sequences [n, dof, H] around plan U [dof, H] and history Hs [dof, H]."""
        H, k = self.horizon, np.arange(n)
        x = np.broadcast_to(plan, (n, self.dof, H)).copy()
        even = k % 2 == 0
        if even.any():
            period = (k[even] // 2) % (H // 2) + H // 2 + 1  # cycles H/2+1 .. H
            cols = H - period[:, None] + np.arange(H)[None, :] % period[:, None]  # [ne, H]
            repeated = history[:, cols].transpose(1, 0, 2)  # [ne, dof, H]
            x[even] = self._t * repeated + (1.0 - self._t) * plan
        std = np.full(n, float(self.history_std))
        std[~even] = spread_stds(self.warm_start_std, self.warm_start_spread, int((~even).sum()))
        noise = rng.standard_normal((n, self.dof, H + 4)) * std[:, None, None]
        for m, c in enumerate(NOISE_FILTER):
            x += c * noise[:, :, m:m + H]
        return x


class Inputs(ABC):
    """A plan's parameters [dof, P] (``nominal``) and the maps every planner needs."""

    nominal: np.ndarray

    @abstractmethod
    def sample(self, n: int, rng: np.random.Generator, keep_nominal: bool) -> np.ndarray:
        """n parameter sets [n, dof, P] around the nominal; with ``keep_nominal``,
        sample 0 is the nominal itself, unperturbed."""

    @abstractmethod
    def inputs(self, params: np.ndarray) -> np.ndarray:
        """Parameters [..., dof, P] -> inputs [..., dof, H], one per control step."""

    @abstractmethod
    def advance(self) -> np.ndarray:
        """The nominal plan's first input [dof]; the plan moves on by one control step."""


class StepInputs(Inputs):
    """One input per control step, sampled with RoboGrammar's history replay (§6.2–§6.4)."""

    def __init__(self, dof: int, horizon: int, history_std: float, warm_start_std: float,
                 warm_start_spread: float = 1.0):
        self.sampler = Sampler(dof, horizon, history_std, warm_start_std, warm_start_spread)
        self.nominal = np.zeros((dof, horizon))  # the plan U
        self.history = np.zeros((dof, horizon))  # the last H applied inputs, oldest first

    def sample(self, n, rng, keep_nominal):
        x = self.sampler.sample(self.nominal, self.history, n, rng)
        if keep_nominal:
            x[0] = self.nominal  # replaces a history-replay sample; the others are unchanged
        return x

    def inputs(self, params):
        return params  # the parameters are the inputs (no copy: the original's exact arrays)

    def advance(self):
        u = self.nominal[:, 0].copy()
        self.history = np.concatenate([self.history[:, 1:], u[:, None]], axis=1)
        self.nominal = np.concatenate([self.nominal[:, 1:], np.zeros((len(u), 1))], axis=1)
        return u


class KnotInputs(Inputs):
    """N knots per joint, evenly over the horizon; the inputs are the spline through them.

    Between updates the plan runs its spline as it stands: the k-th input after the
    knots were set is the spline at control step k (held at the last knot past the
    end). The nominal knots, which the next update samples around, are that spline
    re-sampled at the knot times shifted by the k steps run, as mujoco_mpc's
    ``UpdateNominalPolicy`` re-samples at planning time. With ``replan`` 1 this is the
    re-sampling after every control step; with ``replan`` R it is one re-sampling by R
    steps, not R re-samplings by one: each re-sampling smooths a linear or cubic
    spline a little, and a zero-order hold with knots more than one step apart would
    not move at all under one-step re-samplings (every shifted time falls in the same
    hold), so the plan would stall on its first knot between updates.
    """

    def __init__(self, dof: int, horizon: int, knots: int, interpolation: str, std: float,
                 spread: float = 1.0):
        self.spline = KnotSpline(interpolation, knots, horizon)
        self.std, self.spread = std, spread
        self._knots = np.zeros((dof, knots))  # as set by the last update
        self._run = 0  # control steps run since then

    @property
    def nominal(self) -> np.ndarray:
        if self._run == 0:
            return self._knots
        return self.spline.shifted(self._knots, self._run)

    @nominal.setter
    def nominal(self, knots: np.ndarray) -> None:
        self._knots, self._run = np.asarray(knots, dtype=float), 0

    def sample(self, n, rng, keep_nominal):
        # sample 0 is the nominal for every rule, as in mujoco_mpc's sampling planners:
        # a rule that keeps the nominal needs it, and the others lose one sample of n
        nominal = self.nominal
        std = np.concatenate([[self.std], spread_stds(self.std, self.spread, n - 1)])
        x = nominal + std[:, None, None] * rng.standard_normal((n,) + nominal.shape)
        x[0] = nominal
        return x

    def inputs(self, params):
        return self.spline.inputs(params)

    def advance(self):
        u = self.spline.value(self._knots, self._run)
        self._run += 1
        return u


def make_inputs(config: PlannerConfig, dof: int, horizon: int) -> Inputs:
    """The parameterisation ``config.knots`` asks for."""
    if config.knots == 0:
        return StepInputs(dof, horizon, config.history_std, config.warm_start_std,
                          config.warm_start_spread)
    return KnotInputs(dof, horizon, config.knots, config.interpolation, config.warm_start_std,
                      config.warm_start_spread)

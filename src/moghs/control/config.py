"""Planner settings, with the ``paper``, ``fast``, ``quick`` and ``tiny`` presets."""

from __future__ import annotations

import dataclasses
import json
import math
import numbers

from moghs.config import ConfigError, check_parallelism, with_overrides

SAMPLERS = ("mppi", "ps", "cem")
INTERPOLATIONS = ("zero", "linear", "cubic")


@dataclasses.dataclass(frozen=True)
class PlannerConfig:
    """The sampling planner; the defaults are MPPI as RoboGrammar's ``simulate()`` runs it
    (spec evaluation.md §6.1), and the ``paper`` preset is exactly those defaults.

    ``horizon`` None means "the task's own horizon" (16, or 32 for the wall
    tasks), times ``horizon_scale``: a scale keeps the wall tasks' longer look-ahead
    where one fixed horizon would give every task the same. ``threads`` 0 means all
    cores.

    Planner options (issue 12), each one either in use or at its default:

    - ``sampler``: how one update turns the sampled returns into the new plan.
      ``"mppi"``: the softmax-weighted mean, weights exp(kappa·(R − max R)) (the original).
      ``"ps"``: predictive sampling (mujoco_mpc): the best sample, where sample 0 is
      the unperturbed current plan, so an update never picks a plan predicted worse
      than keeping it. ``"cem"``: the mean of the ``elites`` best samples.
    - ``elites``: for ``"cem"`` only, and then required (1 ≤ elites ≤ both sample
      counts); None otherwise, as there is no sensible default elite count for
      64 and 512 samples alike.
    - ``knots``: 0 parameterises the plan by one input per control step with
      RoboGrammar's history-replay sampler (the original). N ≥ 2 (≤ horizon) puts N
      knots evenly over the horizon's control steps, sampled as the nominal knots plus
      Gaussian noise of std ``warm_start_std``; then ``history_std`` has no use and must
      stay at its default.
    - ``warm_start_spread``: 1 (the original) samples around the plan with noise of std
      ``warm_start_std``; s > 1 gives those samples stds log-uniform from
      warm_start_std / s to warm_start_std · s, so one update tries small and large steps.
    - ``interpolation``: for ``knots`` ≥ 2 only, and then required: ``"zero"``
      (zero-order hold), ``"linear"`` or ``"cubic"`` (see ``moghs.control.interpolation``).
    - ``replan``: control steps run from one plan before the next update (1 = every
      step, the original); at most the horizon, as a plan has no inputs beyond it.
    - ``plan_timestep``: the planner's rollouts integrate with a timestep this many
      times the world's (1, the original: the same model as the main simulation), so
      a control step of the plan is ``interval / plan_timestep`` physics steps and a
      rollout costs that much less; ``interval`` must be a multiple of it. The joint
      motors keep their continuous-time gains, so the planning model is the same ODE
      integrated more coarsely; contacts are softened where the timestep exceeds half
      their time constant (MuJoCo's safe solref). Rewards of a coarse rollout are
      weighted by ``plan_timestep`` so that returns, and with them MPPI's temperature,
      keep their scale. Only the planner's predictions change: the main simulation,
      whose rewards are reported, always runs at the world's own timestep.

    - ``task_warm_start_std``: a task's own sampling noise, in place of ``warm_start_std``
      for the tasks it names (``"spin:1.5"``, or pairs in Python; the other tasks keep
      ``warm_start_std``). As in mujoco_mpc, where each task carries its own
      ``sampling_exploration``, the noise that finds a task's best motion is the task's:
      with few samples, a spin needs steps large enough to turn the body, and walking
      needs small ones to keep a gait (``benchmarks/planner_frontier.py``). The names
      are checked against the task registry where the tasks are known
      (:func:`moghs.tasks.check_planner_tasks`).

    ``kappa`` is the MPPI temperature and must stay at its default with the other samplers.
    Options that need the horizon (``knots``, ``replan``) are checked against it here
    when it is set, and by :meth:`check_horizon` when the task supplies it.
    """
    first_samples: int = 512
    samples: int = 64
    horizon: int | None = None
    interval: int = 16
    episode_len: int = 128
    kappa: float = 1.0
    gamma: float = 0.99
    history_std: float = 0.05
    warm_start_std: float = 0.25
    warm_start_spread: float = 1.0
    threads: int = 0
    sampler: str = "mppi"
    elites: int | None = None
    knots: int = 0
    interpolation: str | None = None
    replan: int = 1
    horizon_scale: float = 1.0
    plan_timestep: int = 1
    task_warm_start_std: tuple[tuple[str, float], ...] = ()

    def __post_init__(self):
        # Every field is checked: a NaN kappa or a negative std was accepted before and
        # silently made every design invalid (NaN weights), which looks like bad designs.
        for name in ("first_samples", "samples", "interval", "episode_len"):
            _whole(name, getattr(self, name), 1)
        if self.horizon is not None:
            _whole("horizon", self.horizon, 2)
        scale = _finite("horizon_scale", self.horizon_scale)
        if not 0 < scale <= 4:
            raise ConfigError(f"field 'horizon_scale' must be in (0, 4], got {self.horizon_scale}")
        if self.horizon is not None and scale != 1.0:
            raise ConfigError(f"field 'horizon_scale' ({self.horizon_scale}) scales the task's own "
                              f"horizon and is not used when field 'horizon' is set "
                              f"({self.horizon}); set one of them")
        kappa = _finite("kappa", self.kappa)
        if kappa <= 0:
            raise ConfigError(f"field 'kappa' must be positive, got {self.kappa}")
        gamma = _finite("gamma", self.gamma)
        if not 0 < gamma <= 1:
            raise ConfigError(f"field 'gamma' must be in (0, 1], got {self.gamma}")
        for name in ("history_std", "warm_start_std"):
            if _finite(name, getattr(self, name)) < 0:
                raise ConfigError(f"field '{name}' must be 0 or more (a standard deviation), "
                                  f"got {getattr(self, name)}")
        if not 1 <= _finite("warm_start_spread", self.warm_start_spread) <= 100:
            raise ConfigError(f"field 'warm_start_spread' must be in [1, 100] (1: every "
                              f"warm-start sample at warm_start_std), got {self.warm_start_spread}")
        if isinstance(self.threads, bool) or not isinstance(self.threads, numbers.Integral):
            raise ConfigError(f"field 'threads' must be a whole number (0 for all cores), "
                              f"got {self.threads!r}")
        # above the cores: lowered with a ParallelismWarning (see check_parallelism)
        object.__setattr__(self, "threads", check_parallelism("field 'threads'", self.threads))
        object.__setattr__(self, "task_warm_start_std", _task_stds(self.task_warm_start_std))
        self._check_options()

    def _check_options(self) -> None:
        # A setting that is accepted but has no effect reads as "tried, made no difference":
        # every option is either used by the chosen planner or left at its default.
        _choice("sampler", self.sampler, SAMPLERS)
        if self.sampler != "mppi" and self.kappa != _DEFAULT_KAPPA:
            raise ConfigError(f"field 'kappa' is the MPPI temperature and is not used when "
                              f"field 'sampler' is '{self.sampler}'; leave it at "
                              f"{_DEFAULT_KAPPA} or use sampler 'mppi'")
        if self.sampler == "cem":
            if self.elites is None:
                raise ConfigError("field 'elites' must be set when field 'sampler' is 'cem' "
                                  "(how many of the best samples are averaged)")
            _whole("elites", self.elites, 1)
            if self.elites > min(self.samples, self.first_samples):
                raise ConfigError(f"field 'elites' ({self.elites}) must be at most field "
                                  f"'samples' ({self.samples}) and field 'first_samples' "
                                  f"({self.first_samples})")
        elif self.elites is not None:
            raise ConfigError(f"field 'elites' is only used when field 'sampler' is 'cem', "
                              f"not '{self.sampler}'; leave it unset (None)")
        _whole("knots", self.knots, 0)
        if self.knots == 0:
            if self.interpolation is not None:
                raise ConfigError("field 'interpolation' is only used when field 'knots' is 2 "
                                  "or more (knots 0 is one input per control step); leave it "
                                  "unset (None)")
        else:
            if self.knots < 2:
                raise ConfigError(f"field 'knots' must be 0 (one input per control step) or "
                                  f"at least 2, got {self.knots}")
            if self.interpolation is None:
                raise ConfigError(f"field 'interpolation' must be set when field 'knots' is "
                                  f"{self.knots}: one of {', '.join(INTERPOLATIONS)}")
            _choice("interpolation", self.interpolation, INTERPOLATIONS)
            if self.history_std != _DEFAULT_HISTORY_STD:
                raise ConfigError(f"field 'history_std' is only used by the history-replay "
                                  f"samples of field 'knots' 0, not with knots {self.knots} "
                                  f"(those sample with field 'warm_start_std'); leave it at "
                                  f"{_DEFAULT_HISTORY_STD}")
        _whole("replan", self.replan, 1)
        _whole("plan_timestep", self.plan_timestep, 1)
        if self.interval % self.plan_timestep:
            raise ConfigError(f"field 'plan_timestep' ({self.plan_timestep}) must divide field "
                              f"'interval' ({self.interval}): a control step of the plan is a "
                              f"whole number of coarse physics steps")
        if self.horizon is not None:
            self.check_horizon(self.horizon)

    @property
    def plan_substeps(self) -> int:
        """Physics steps of one control step in the planner's rollouts (``interval`` on the
        world's own step, fewer on a coarser planning model)."""
        return self.interval // self.plan_timestep

    def for_task(self, task: str) -> "PlannerConfig":
        """The planner one episode of ``task`` runs: its own noise where the config names
        one, and no per-task entries left (so a task's planner reads as one plain config)."""
        if not self.task_warm_start_std:
            return self
        stds = dict(self.task_warm_start_std)
        return dataclasses.replace(self, warm_start_std=stds.get(task, self.warm_start_std),
                                   task_warm_start_std=())

    def horizon_for(self, task_horizon: int) -> int:
        """The horizon an episode of a task with its own ``task_horizon`` plans with."""
        if self.horizon is not None:
            return self.horizon
        return max(2, round(task_horizon * self.horizon_scale))

    def check_horizon(self, horizon: int) -> None:
        """The options that must fit the horizon, for the horizon an episode will use
        (``horizon`` None defers these checks to the task, which knows its horizon)."""
        _whole("horizon", horizon, 2)
        if self.replan > horizon:
            raise ConfigError(f"field 'replan' ({self.replan}) must be at most the horizon "
                              f"({horizon} control steps; field 'horizon', or the task's when "
                              f"it is None): a plan has no inputs beyond it")
        if self.knots > horizon:
            raise ConfigError(f"field 'knots' ({self.knots}) must be at most the horizon "
                              f"({horizon} control steps; field 'horizon', or the task's when "
                              f"it is None): with more knots than control steps, some knots "
                              f"would change no input")


def update_steps(config: PlannerConfig) -> range:
    """The control steps j before which the episode loop updates the plan with
    ``config.samples`` samples (after the first update, with ``first_samples``)."""
    return range(0, config.episode_len, config.replan)


def updates_per_episode(config: PlannerConfig) -> int:
    """Updates in one full episode: the first, then one every ``replan`` control steps."""
    return 1 + math.ceil(config.episode_len / config.replan)


def physics_steps_per_evaluation(config: PlannerConfig, horizon: int | None = None) -> int:
    """Physics steps of one full planned episode (``Episode.physics_steps``) for a
    reward without sensors, with ``horizon`` (default: ``config.horizon``):

        (first_samples + ⌈episode_len / replan⌉·samples)·H·(interval / plan_timestep)
        + episode_len·interval

    A reward that needs sensors adds one step per planner rollout (first_samples +
    ⌈episode_len / replan⌉·samples), not counted here. An episode cut short by a
    blow-up counts fewer, and a robot without joints only the last term (nothing to plan).
    """
    horizon = config.horizon if horizon is None else horizon
    if horizon is None:
        raise ConfigError("the horizon is needed to count physics steps: field 'horizon' is "
                          "None (the task's own) and none was given")
    config.check_horizon(horizon)
    rollout = horizon * config.plan_substeps
    later = updates_per_episode(config) - 1
    return (config.first_samples * rollout + later * config.samples * rollout
            + config.episode_len * config.interval)


def stored_fields(config: PlannerConfig) -> dict:
    """The fields as JSON stores them (a task's own settings as lists, not tuples), so a
    planner read back from a file compares equal to the same planner resolved now."""
    return json.loads(json.dumps(dataclasses.asdict(config)))


def with_new_defaults(stored: dict) -> dict:
    """Stored fields with every field added to PlannerConfig since then at its default:
    what the moghs that stored them planned with."""
    return {**stored_fields(PlannerConfig()), **stored}


_DEFAULT_KAPPA = PlannerConfig.kappa
_DEFAULT_HISTORY_STD = PlannerConfig.history_std


def _whole(name: str, value, least: int) -> None:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise ConfigError(f"field '{name}' must be a whole number, got {value!r}")
    if value < least:
        raise ConfigError(f"field '{name}' must be at least {least}, got {value}")


def _finite(name: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ConfigError(f"field '{name}' must be a number, got {value!r}")
    if not math.isfinite(value):
        raise ConfigError(f"field '{name}' must be a finite number, got {value}")
    return float(value)


def _task_stds(value) -> tuple[tuple[str, float], ...]:
    """``"spin:1.5, wall:0.75"``, a mapping or (name, std) pairs -> sorted pairs, so equal
    settings compare and hash equal however they were written."""
    field = "field 'task_warm_start_std'"
    if isinstance(value, str):
        pairs = []
        for part in (p.strip() for p in value.split(",")):
            if not part:
                continue
            name, sep, std = part.partition(":")
            if not sep:
                raise ConfigError(f"{field} expects task:std pairs separated by commas "
                                  f"(e.g. spin:1.5), got {part!r}")
            try:
                pairs.append((name.strip(), float(std)))
            except ValueError:
                raise ConfigError(f"{field}: the std of task '{name.strip()}' must be a number, "
                                  f"got {std.strip()!r}") from None
    elif isinstance(value, dict):
        pairs = list(value.items())
    else:
        try:
            pairs = [tuple(p) for p in value]
        except TypeError:
            raise ConfigError(f"{field} expects task:std pairs, got {value!r}") from None
    out = {}
    for pair in pairs:
        if len(pair) != 2 or not isinstance(pair[0], str) or not pair[0]:
            raise ConfigError(f"{field} expects (task name, std) pairs, got {pair!r}")
        name, std = pair
        if name in out:
            raise ConfigError(f"{field} names task '{name}' twice")
        if _finite(f"task_warm_start_std' for task '{name}", std) < 0:
            raise ConfigError(f"{field}: the std of task '{name}' must be 0 or more, got {std}")
        out[name] = float(std)
    return tuple(sorted(out.items()))


def _choice(name: str, value, choices: tuple[str, ...]) -> None:
    if not isinstance(value, str) or value not in choices:
        raise ConfigError(f"field '{name}' must be one of {', '.join(choices)}, got {value!r}")


PRESETS: dict[str, PlannerConfig] = {
    "paper": PlannerConfig(),
    # Cheaper planners: the same MPPI with fewer samples, chosen from
    # benchmarks/planner_frontier.py (results/planner-frontier/, world version 2). At a fixed
    # budget of physics steps, planning on a coarser model (plan_timestep) with more samples
    # beat every other option of the grid; then few samples updated at every control step
    # beat more samples updated every few steps, a shorter horizon, predictive sampling,
    # CEM and cubic-spline knots.
    # fast: for searches with planner objectives, at <= 1/8 of paper's physics steps
    # (268,288 per evaluation at horizon 16): 16 samples per update on a model with 2x the
    # world's step (contacts exactly the world's), with twice the original's sampling noise
    # on the warm-started plan (warm_start_std 0.5; few samples need larger steps to find
    # what 64 find with small ones), and spin's own noise 1.5 (task_warm_start_std). The
    # noise that finds a task's best motion is the task's: over the frontier's workload,
    # noise 0.5 walks closest to paper (paired differences flat -0.07 +- 0.11, frozen -0.22,
    # wall -0.34, jump 0.00) but spins no better than paper (-0.10 +- 0.47), while 1.5 spins
    # 2.1 units better but walks half a unit worse (flat -0.69). Each task with its own
    # noise, fast's workload mean is 4.856 against paper's 4.562, and no walking task scores
    # lower than with 0.5 alone (the same evaluations, bit for bit). A planner stands in for
    # the best motion a design has, so a higher reward on a task is a better estimate of it;
    # paper, the original's controller, spins less than these designs can.
    "fast": PlannerConfig(first_samples=32, samples=16, plan_timestep=2, warm_start_std=0.5,
                          task_warm_start_std=(("spin", 1.5),)),
    # quick: for demos and CI, on which the README Flat design walks: 8 samples per update on
    # a model with 4x the world's step, over 3/4 of each task's horizon (51,968 steps at
    # horizon 16, 1/43 of paper's), with fast's sampling noise (warm_start_std 0.5). Against
    # the previous quick (4 samples at 2x the step over the whole horizon, 69,632 steps) it
    # costs a quarter less physics. The noise is fast's since session 15: at the original's
    # 0.25 the README Flat design walked (flat, seeds 0-9: 4.533, 8 of 10 seeds 1.5 m or
    # more; with 0.5 4.544, 9 of 10) but the walkers a search finds did not
    # (benchmarks/searched_walkers.py: results/searched-walkers/), and the frontier workload
    # scored 3.460 (0.5: 3.661, flat 4.274 -> 4.507, spin 0.652 -> 1.322). Spin has fast's
    # own noise, 1.5, too: spin 1.322 -> 2.529 and the workload 3.902, every other task
    # planned as before (noise 2: spin 2.273; fast's spin at 2: 6.367, at 1.5 6.109, so
    # neither preset's spin noise is tuned beyond the grid's 1.5).
    "quick": PlannerConfig(first_samples=16, samples=8, plan_timestep=4, horizon_scale=0.75,
                           warm_start_std=0.5, task_warm_start_std=(("spin", 1.5),)),
    # tiny: a smoke test of the whole pipeline (16 control steps, horizon 4, 17,664 steps);
    # robots barely move. What `quick` was up to world version 1.
    "tiny": PlannerConfig(first_samples=16, samples=16, horizon=4, episode_len=16),
}


def planner_preset(name: str = "paper", overrides=None) -> PlannerConfig:
    try:
        base = PRESETS[name]
    except KeyError:
        raise ConfigError(f"unknown preset '{name}'; known presets: {', '.join(PRESETS)}") from None
    return with_overrides(base, overrides)

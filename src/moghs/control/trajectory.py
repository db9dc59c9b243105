"""The physics states of a replayed episode, for pictures and analysis.

The states come from the very simulation that scores an episode
(:class:`~moghs.control.simulation.MainSimulation`, one ``mujoco.rollout`` call
per control step), so a replay shows exactly the motion whose reward was
reported, not a re-simulation that could drift from it.
"""

from __future__ import annotations

import numpy as np

from moghs.sim.world import World

from .simulation import MainSimulation


class _NoReward:
    """The main simulation wants a reward; states do not depend on it, so pay nothing."""
    needs_sensors = False

    def __call__(self, states, sensors):
        return np.zeros(states.shape[:-1])


def replay_states(world: World, inputs: np.ndarray, interval: int, every: int = 1) -> np.ndarray:
    """Full physics states ([n, nstate], ``World.get_state`` layout) of replaying ``inputs``.

    Row 0 is the spawn state, then the state after every ``every``-th physics
    step (counted over the whole episode). A blow-up ends the replay: its
    control step contributes its states only up to the last finite one, so that
    everything returned can be drawn.
    """
    if every < 1:
        raise ValueError(f"'every' must be at least 1, got {every}")
    if interval < 1:
        raise ValueError(f"'interval' must be at least 1, got {interval}")
    inputs = np.asarray(inputs, dtype=float)
    if inputs.ndim == 1 and world.dof == 1:
        inputs = inputs[:, None]
    if inputs.ndim != 2 or inputs.shape[1] != world.dof:
        raise ValueError(f"inputs must be [episode_len, {world.dof}] for this robot, "
                         f"got shape {list(inputs.shape)}")
    main = MainSimulation(world, _NoReward(), interval)
    kept = [main.state.copy()]
    done = 0  # physics steps so far
    for u in inputs:
        before = main.steps
        _, reason = main.step(u)
        if main.steps > before:
            states = main.last_states
            if reason is not None:
                finite = np.all(np.isfinite(states), axis=1)
                states = states[:int(np.argmin(finite)) if not finite.all() else len(states)]
            first = (-done - 1) % every  # index in this block of physics step k*every
            kept.extend(states[first::every])
            done += interval
        if reason is not None:
            break
    return np.array(kept)

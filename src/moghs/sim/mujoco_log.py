"""MuJoCo's warnings, sent to Python's logging instead of the terminal and ./MUJOCO_LOG.TXT.

A sampling planner drives some of its samples into unstable states (a coarse model, large
noise on the controls), and MuJoCo's default handler prints "Nan, Inf or huge value in
QACC ... The simulation is unstable" for each such rollout, from every worker process, over
the progress bar, and appends it to ``MUJOCO_LOG.TXT`` in whatever directory the user runs
moghs from: a 60-episode B = 8 demo-like search printed 11 of them. The messages tell a user
nothing to act on. A sample that blows up only loses the planner's vote (its clock stops, see
:func:`moghs.control.simulation.stalled`), and the simulation whose rewards are reported is
checked through ``MjData.warning``, whose counters MuJoCo keeps whatever the handler does
(:func:`moghs.control.simulation.blow_up_reason`). So while moghs evaluates, they go to the
logger ``moghs.mujoco`` at DEBUG level, where ``logging.basicConfig(level=logging.DEBUG)``
shows them.

The handler is process-wide in MuJoCo, so it is set for the length of a block and the
previous one is put back: a program that uses moghs as a library keeps its own handler
outside moghs's evaluations. MuJoCo calls it from its rollout threads; the binding takes
the GIL for the call.
"""

from __future__ import annotations

import contextlib
import logging
import threading

import mujoco

LOGGER = logging.getLogger("moghs.mujoco")
_lock = threading.Lock()
_depth = 0
_previous = None


def _log(message: str) -> None:
    LOGGER.debug("MuJoCo: %s", message.strip())


@contextlib.contextmanager
def mujoco_warnings_logged():
    """Send MuJoCo's warnings to the ``moghs.mujoco`` logger inside the block.

    Re-entrant and safe from several threads at once: the first block in sets the handler,
    the last one out restores what was there before.
    """
    global _depth, _previous
    with _lock:
        if _depth == 0:
            _previous = mujoco.get_mju_user_warning()
            mujoco.set_mju_user_warning(_log)
        _depth += 1
    try:
        yield
    finally:
        with _lock:
            _depth -= 1
            if _depth == 0:
                mujoco.set_mju_user_warning(_previous)
                _previous = None

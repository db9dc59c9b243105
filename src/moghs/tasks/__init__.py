"""Tasks (objectives): a registry of what designs are scored on.

``moghs.tasks.list_tasks()`` names them; ``get_task(name, **config_overrides)``
makes one; ``evaluate_design(rules, ["flat", "design"])`` scores a design.
"""

from . import catalog  # noqa: F401  (registers the built-in tasks)
from .base import (KINDS, MPCTask, Task, TaskResult, TASKS, UnknownTaskError, check_planner_tasks,
                   get_task, list_tasks, make_reward, parse_task_list, register_task)
from .evaluate import evaluate_design, evaluate_robot

__all__ = ["KINDS", "MPCTask", "Task", "TaskResult", "TASKS", "UnknownTaskError",
           "check_planner_tasks", "get_task",
           "list_tasks", "make_reward", "parse_task_list", "register_task", "evaluate_design",
           "evaluate_robot"]

# last, so that a plugin importing moghs.tasks finds every name above
from moghs.plugins import load_plugins as _load_plugins  # noqa: E402

_load_plugins("moghs.tasks")

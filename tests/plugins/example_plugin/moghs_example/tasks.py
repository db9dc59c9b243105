"""A design-only task: how many links end in a limb tip (no simulation)."""

import dataclasses
import time

from moghs.tasks import Task, register_task


@dataclasses.dataclass(frozen=True)
class LimbsConfig:
    scale: float = 1.0


@register_task("limbs", "design", "number of leaf links (limb tips), no simulation")
class Limbs(Task):
    @classmethod
    def default_config(cls):
        return LimbsConfig()

    def evaluate(self, robot, presim, seed, planner, threads=0, inputs=None, progress=None):
        start = time.perf_counter()
        parents = {link.parent for link in robot.links}
        leaves = sum(1 for i in range(len(robot.links)) if i not in parents)
        return self._finish(self.config.scale * leaves, True, None, start, 0)

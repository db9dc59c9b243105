"""The progress bar of search runs (``moghs search``, ``resume``, ``compare``)."""

from __future__ import annotations

import sys
import time


class ProgressBar:
    """tqdm bar for a search run: evaluations (the episodes where a run has one design per
    episode; ``--batch B`` makes B per episode), what the algorithm reports of itself (its
    ``progress()``: ε for GHS and MOGHS, the generation for NSGA-II), evaluations per
    minute, front size, HV. ``total`` and ``initial`` count evaluations."""

    def __init__(self, total: int, initial: int, quiet: bool, desc: str | None = None,
                 position: int | None = None):
        from tqdm import tqdm
        # position: the bar's line where several runs progress at once (compare on a cluster)
        self.bar = tqdm(total=total, initial=initial, unit="eval", desc=desc, disable=quiet,
                        dynamic_ncols=True, file=sys.stderr, position=position)
        self.started = time.perf_counter()
        self.first = initial
        self.last_hv_at = -1
        self.hv = 0.0

    def __call__(self, p) -> None:
        from moghs.experiments.metrics import hypervolume
        done = p.evaluations
        if len(p.archive) and (done - self.last_hv_at >= 10 or p.episode == p.total):
            self.hv = hypervolume(p.archive.points())
            self.last_hv_at = done
        minutes = (time.perf_counter() - self.started) / 60.0
        rate = (done - self.first) / minutes if minutes > 0 else 0.0
        post = {k: (f"{v:.3f}" if isinstance(v, float) else v) for k, v in p.algorithm.items()}
        post.update({"evals/min": f"{rate:.1f}", "front": len(p.archive), "HV": f"{self.hv:.3f}"})
        self.bar.set_postfix(post, refresh=False)
        self.bar.update(done - self.bar.n)

    def close(self):
        self.bar.close()

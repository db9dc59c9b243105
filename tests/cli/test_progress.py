"""The search progress bar shows what each algorithm reports of itself."""

from __future__ import annotations

import numpy as np

from moghs.cli.progress import ProgressBar
from moghs.search import ParetoArchive, Progress


def _progress(algorithm: dict) -> Progress:
    archive = ParetoArchive(2)
    archive.insert("k", [0], np.array([1.0, 2.0]))
    return Progress(1, 4, algorithm, archive, 1, 0.1, None)


def test_the_bar_shows_each_algorithm_s_own_numbers(capsys):
    bar = ProgressBar(4, 0, quiet=False)
    bar(_progress({"generation": 3, "lookups": 5}))
    bar.bar.refresh()
    bar.close()
    err = capsys.readouterr().err
    assert "generation=3" in err and "lookups=5" in err and "front=1" in err
    bar = ProgressBar(4, 0, quiet=False)
    bar(_progress({"eps": 0.5}))
    bar.bar.refresh()
    bar.close()
    assert "eps=0.500" in capsys.readouterr().err

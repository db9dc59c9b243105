"""What machine a measurement ran on, in the words a reader compares timings by.

``platform.processor()`` is empty or just ``x86_64`` on Linux, so a benchmark that printed
it did not say whether two timings came from the same kind of CPU; timings on shared
2-core machines vary by the CPU model as much as by the load.
"""

from __future__ import annotations

import os
import platform
from pathlib import Path

CPUINFO = Path("/proc/cpuinfo")


def cpu_model(cpuinfo: Path = CPUINFO) -> str:
    """The CPU's model name (Linux: /proc/cpuinfo), else what ``platform`` knows."""
    try:
        for line in cpuinfo.read_text().splitlines():
            key, sep, value = line.partition(":")
            if sep and key.strip() == "model name" and value.strip():
                return value.strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown CPU"


def describe(cpuinfo: Path = CPUINFO) -> str:
    """``"2 cores (AMD EPYC 7B13)"``: the line benchmarks print with their timings."""
    return f"{os.cpu_count() or 1} cores ({cpu_model(cpuinfo)})"

"""moghs.machine names the CPU model, which ``platform.processor()`` does not on Linux."""

from __future__ import annotations

import os

from moghs.machine import cpu_model, describe


def test_the_model_name_is_read_from_cpuinfo(tmp_path):
    info = tmp_path / "cpuinfo"
    info.write_text("processor\t: 0\nvendor_id\t: AuthenticAMD\n"
                    "model name\t: AMD EPYC 7B13 64-Core Processor\nflags\t\t: fpu\n")
    assert cpu_model(info) == "AMD EPYC 7B13 64-Core Processor"
    assert describe(info) == f"{os.cpu_count()} cores (AMD EPYC 7B13 64-Core Processor)"


def test_without_cpuinfo_it_falls_back_to_platform(tmp_path):
    assert cpu_model(tmp_path / "missing")  # never empty
    info = tmp_path / "cpuinfo"
    info.write_text("processor\t: 0\nmodel name\t:\n")  # an empty model name is no name
    assert cpu_model(info) == cpu_model(tmp_path / "missing")

"""The machine a benchmark ran on, in one line, for every script in this folder."""

from __future__ import annotations

import os
import platform
from pathlib import Path


def cpu_model() -> str:
    """The CPU's model name from /proc/cpuinfo, or the platform's guess elsewhere."""
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.exists():
        for line in cpuinfo.read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    return platform.processor() or platform.machine()


def describe_machine() -> str:
    """CPU, cores, OS and Python, e.g. ``Intel Xeon, 2 cores, x86_64 Linux 6.1, Python 3.11``."""
    return (
        f"{cpu_model()}, {os.cpu_count()} cores, {platform.machine()} {platform.system()} "
        f"{platform.release()}, Python {platform.python_version()}"
    )

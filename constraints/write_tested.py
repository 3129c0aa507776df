"""Write ``constraints/tested.txt``: the exact packages of the environment the tests ran in.

Run it with the Python of the virtual environment in which the README's test command passed::

    .venv/bin/python constraints/write_tested.py

Then ``pip install -c constraints/tested.txt '.[test]'`` reproduces that environment (ose-marl
itself comes from the checkout). The file is written from ``importlib.metadata``, never by hand;
its header names the Python, the platform and the date, and an existing file is replaced
atomically (a crash leaves the old file or the new one, never half of one).
"""

from __future__ import annotations

import datetime
import importlib.metadata
import os
import platform
import sys
import tempfile
from pathlib import Path

OUT = Path(__file__).resolve().parent / "tested.txt"
#: The project itself and the installer's own packages: not constraints of the environment.
LEFT_OUT = {"ose-marl", "pip", "setuptools", "wheel"}


def canonical(name: str) -> str:
    """PEP 503's normalised name: ``Stable_Baselines3`` -> ``stable-baselines3``."""
    return "-".join(name.replace("_", "-").replace(".", "-").lower().split("-"))


def pins() -> list[str]:
    """``name==version`` of every installed distribution but :data:`LEFT_OUT`, sorted by name."""
    found = {
        canonical(dist.metadata["Name"]): dist.version
        for dist in importlib.metadata.distributions()
        if dist.metadata["Name"]
    }
    return [f"{name}=={version}" for name, version in sorted(found.items()) if name not in LEFT_OUT]


def write(path: Path = OUT) -> Path:
    today = datetime.datetime.now(datetime.UTC).date().isoformat()
    header = [
        "# The exact set the tests and the docs' figures ran with (pip install -c this file).",
        f"# Written by constraints/write_tested.py on {today}: Python {platform.python_version()}"
        f" on {platform.system()} {platform.machine()}.",
    ]
    text = "\n".join([*header, *pins()]) + "\n"
    with tempfile.NamedTemporaryFile("w", dir=path.parent, delete=False, suffix=".tmp") as tmp:
        tmp.write(text)
        tmp.flush()
        os.fsync(tmp.fileno())
    os.replace(tmp.name, path)
    return path


if __name__ == "__main__":
    if sys.prefix == sys.base_prefix:
        sys.exit("constraints/write_tested.py: run it with a virtual environment's Python")
    print(f"wrote {write()}")

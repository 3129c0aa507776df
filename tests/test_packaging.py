"""What the distribution is: what ``pip install .`` puts into site-packages, what the sdist and
the wheel hold and declare, and the citation file.

One top-level name, ``ose_marl``: PyPI's ``envs`` and ``viz`` are other people's packages, and
installing ose-marl beside either must not overwrite their files, so the repository's ``envs/``
and ``viz/`` install as ``ose_marl.envs`` and ``ose_marl.viz``. The first checks read the
installed distribution's metadata (importlib.metadata), not the source tree; the build checks
(``slow``) build the sdist and the wheel from a copy of the checkout, as a release would.
"""

from __future__ import annotations

import importlib.metadata
import json
import re
import shutil
import subprocess
import sys
import sysconfig
import tarfile
import tomllib
import zipfile
from dataclasses import dataclass
from pathlib import Path

import jsonschema
import pytest
import yaml

ROOT = Path(__file__).resolve().parent.parent
PROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]

#: The installed distribution: looked up in site-packages only, since pip leaves an
#: ``ose_marl.egg-info`` of the build in the checkout, which ``python -m pytest`` would find first.
(DIST,) = importlib.metadata.distributions(name="ose-marl", path=[sysconfig.get_paths()["purelib"]])


def editable() -> bool:
    text = DIST.read_text("direct_url.json")
    return bool(text) and json.loads(text).get("dir_info", {}).get("editable", False)


def test_the_only_top_level_name_is_ose_marl() -> None:
    assert DIST.read_text("top_level.txt").split() == ["ose_marl"]
    if editable():
        return  # an editable install holds a path hook, not the files; CI installs a wheel
    installed = {
        Path(str(file)).parts[0]
        for file in DIST.files
        if not str(file).startswith("..")  # the ose-marl script in bin/
        and not Path(str(file)).parts[0].endswith(".dist-info")
    }
    assert installed == {"ose_marl"}


def test_world_and_dashboard_are_subpackages_and_the_registry_entry_points_there() -> None:
    import pettingzoo

    from ose_marl.envs import ENV_ID, grid_navigation_v0

    assert grid_navigation_v0.__name__ == "ose_marl.envs.grid_navigation_v0"
    env = pettingzoo.make("parallel", ENV_ID, map="corridor")
    assert type(env.unwrapped).__module__ == "ose_marl.envs.grid_navigation_v0"


def test_importing_the_world_loads_no_learning_code() -> None:
    """A PettingZoo user imports the env alone: no numba kernels, no polars, no rerun."""
    script = (
        "import sys; from ose_marl.envs import grid_navigation_v0; "
        "print(sorted(m for m in sys.modules if m.split('.')[0] in "
        "('ose_marl', 'polars', 'rerun', 'matplotlib')))"
    )
    loaded = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, check=True
    ).stdout
    assert eval(loaded) == [
        "ose_marl",
        "ose_marl.envs",
        "ose_marl.envs.arguments",
        "ose_marl.envs.core",
        "ose_marl.envs.generator_options",
        "ose_marl.envs.generators",
        "ose_marl.envs.grid",
        "ose_marl.envs.grid_navigation_v0",
        "ose_marl.envs.maps",
        "ose_marl.envs.observations",
        "ose_marl.envs.palette",
        "ose_marl.envs.rendering",
    ]


def test_the_package_names_resolve_lazily() -> None:
    import ose_marl

    assert ose_marl.TrainConfig.__module__ == "ose_marl.config"
    with pytest.raises(AttributeError, match="has no attribute 'nope'"):
        _ = ose_marl.nope


# -- the citation file ---------------------------------------------------------------------------

#: The CFF 1.2.0 schema as rs-metadata ships it (read as data: none of its code runs).
CFF_SCHEMA = importlib.metadata.distribution("rs-metadata").locate_file(
    "rs_metadata/data/cff-1.2.0.schema.json"
)


class _CffLoader(yaml.SafeLoader):
    """YAML as CFF tools read it: a date stays the string the schema checks (``date-released:
    2026-01-31`` unquoted is valid CFF), not a ``datetime.date``."""


_CffLoader.yaml_implicit_resolvers = {
    first: [(tag, regexp) for tag, regexp in resolvers if tag != "tag:yaml.org,2002:timestamp"]
    for first, resolvers in yaml.SafeLoader.yaml_implicit_resolvers.items()
}


def test_the_citation_file_is_valid_cff_1_2_0() -> None:
    schema = json.loads(Path(str(CFF_SCHEMA)).read_text(encoding="utf-8"))
    assert schema["$id"] == "https://citation-file-format.github.io/1.2.0/schema.json"
    citation = yaml.load((ROOT / "CITATION.cff").read_text(encoding="utf-8"), Loader=_CffLoader)
    validator = jsonschema.Draft7Validator(
        schema, format_checker=jsonschema.Draft7Validator.FORMAT_CHECKER
    )
    errors = [
        f"{'/'.join(map(str, error.absolute_path)) or '(top)'}: {error.message}"
        for error in validator.iter_errors(citation)
    ]
    assert not errors, "CITATION.cff is not valid CFF 1.2.0:\n" + "\n".join(errors)


def test_the_citation_file_agrees_with_pyproject() -> None:
    citation = yaml.load((ROOT / "CITATION.cff").read_text(encoding="utf-8"), Loader=_CffLoader)
    assert citation["title"] == PROJECT["name"]
    assert citation["version"] == PROJECT["version"]
    assert citation["license"] == PROJECT["license"]
    assert [reference["type"] for reference in citation["references"]] == ["article"]


# -- the sdist and the wheel -------------------------------------------------------------------

#: What the copy of the checkout leaves out: a build writes ``ose_marl.egg-info`` and ``build/``
#: into its source folder, which ``python -m pytest`` in the checkout would then find (see
#: ``DIST``), and none of these belongs in a release.
NOT_SOURCE = shutil.ignore_patterns(
    ".git", ".venv", "results", "recordings", "test-output", "build", "dist", "*.egg-info",
    "__pycache__", ".pytest_cache", ".hypothesis",
)  # fmt: skip
#: A warning line of the build...
WARNING = re.compile(r"warn|deprecat", re.IGNORECASE)
#: ... about the project's own metadata or configuration (setuptools' ``project.license`` and
#: ``License classifiers`` deprecations, a ``SetuptoolsDeprecationWarning`` of any kind), not
#: about the machine (``byte-compiling is disabled`` under ``PYTHONDONTWRITEBYTECODE``).
ABOUT_THE_PROJECT = re.compile(
    r"project|licen[cs]e|classifier|pyproject|setup\.cfg|metadata|setuptools", re.IGNORECASE
)


@dataclass(frozen=True)
class Built:
    sdist: Path
    wheel: Path
    log: str


@pytest.fixture(scope="module")
def built(tmp_path_factory: pytest.TempPathFactory) -> Built:
    """``python -m build`` on a copy of the checkout: the sdist, then the wheel built from the
    sdist (so the wheel proves the sdist complete), each in a fresh isolated environment with
    the newest setuptools that ``[build-system] requires`` allows."""
    folder = tmp_path_factory.mktemp("build")
    source, out = folder / "source", folder / "dist"
    shutil.copytree(ROOT, source, symlinks=True, ignore=NOT_SOURCE)  # ose_marl/envs stays a link
    build = subprocess.run(
        [sys.executable, "-m", "build", "--outdir", str(out), str(source)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    log = build.stdout + build.stderr
    assert build.returncode == 0, log
    (sdist,) = out.glob("*.tar.gz")
    (wheel,) = out.glob("*.whl")
    return Built(sdist, wheel, log)


def dist_info() -> str:
    return f"{PROJECT['name'].replace('-', '_')}-{PROJECT['version']}.dist-info"


@pytest.mark.slow
def test_the_build_warns_about_nothing_in_the_project_s_metadata(built: Built) -> None:
    warnings = [
        line
        for line in built.log.splitlines()
        if WARNING.search(line) and ABOUT_THE_PROJECT.search(line)
    ]
    assert not warnings, "\n".join(warnings) + "\n\nthe whole build log:\n" + built.log


@pytest.mark.slow
def test_the_wheel_declares_the_mit_licence_and_ships_its_text(built: Built) -> None:
    with zipfile.ZipFile(built.wheel) as wheel:
        metadata = wheel.read(f"{dist_info()}/METADATA").decode()
        licence = wheel.read(f"{dist_info()}/licenses/LICENSE")
    headers = metadata.split("\n\n", 1)[0].splitlines()
    assert "Metadata-Version: 2.4" in headers  # the first version with License-Expression
    assert "License-Expression: MIT" in headers
    assert "License-File: LICENSE" in headers
    assert not [line for line in headers if line.startswith(("License:", "Classifier: License"))]
    assert licence == (ROOT / "LICENSE").read_bytes()


@pytest.mark.slow
def test_the_wheel_holds_only_ose_marl_and_its_dist_info(built: Built) -> None:
    with zipfile.ZipFile(built.wheel) as wheel:
        names = wheel.namelist()
    assert {name.split("/", 1)[0] for name in names} == {"ose_marl", dist_info()}
    # The linked folders are in it, as subpackages.
    assert {"ose_marl/envs/__init__.py", "ose_marl/viz/__init__.py"} <= set(names)


@pytest.mark.slow
def test_the_sdist_ships_the_licence(built: Built) -> None:
    top = f"{PROJECT['name'].replace('-', '_')}-{PROJECT['version']}"
    with tarfile.open(built.sdist) as sdist:
        licence = sdist.extractfile(f"{top}/LICENSE").read()
        metadata = sdist.extractfile(f"{top}/PKG-INFO").read().decode()
    assert licence == (ROOT / "LICENSE").read_bytes()
    assert "License-Expression: MIT" in metadata.split("\n\n", 1)[0].splitlines()

"""Dependencies stated as a user needs them (issue 14): every third-party import is declared.

* the package's imports (module level and inside functions; those guarded by ``except
  ImportError`` are optional) are setup.py's ``install_requires`` (as installed: the
  distribution's metadata) or ROS 2 packages that package.xml declares;
* every ``install_requires`` is pinned in requirements.txt and has its package.xml key;
* the tests', benchmarks' and launch file's imports are pinned in requirements.txt or
  requirements-dev.txt, or are ROS 2 packages of package.xml;
* every line of both requirement files is pinned (``==``) and none is in both.

A new user's install itself (a fresh venv with the ROS 2 wheels, ``pip install .``, every module
imported) is ``bash .ci/check_install``: minutes of downloads, not part of the tests.
"""
from __future__ import annotations

import ast
import re
import sys
import xml.etree.ElementTree as ET
from functools import cache
from importlib import metadata
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = "puma_uncertainty"
# package.xml's rosdep key of a PyPI distribution, where it is not python3-<name>[-pip]
ROSDEP_NAMES = {"pyyaml": "yaml"}


def _norm(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def _guarded(tree: ast.AST) -> set[int]:
    """ids of the import nodes inside a ``try`` that catches ImportError (optional imports)."""
    out: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Try) and any(
                isinstance(h.type, ast.Name) and h.type.id in ("ImportError", "ModuleNotFoundError")
                for h in node.handlers):
            out |= {id(n) for stmt in node.body for n in ast.walk(stmt)}
    return out


def third_party_imports(*folders: str) -> dict[str, set[str]]:
    """Top-level module -> the files importing it, for every non-optional import of ``folders``."""
    local = {p.stem for folder in ("test", "bench") for p in (ROOT / folder).glob("*.py")}
    found: dict[str, set[str]] = {}
    for folder in folders:
        for path in sorted((ROOT / folder).rglob("*.py")):
            tree = ast.parse(path.read_text())
            optional = _guarded(tree)
            for node in ast.walk(tree):
                if id(node) in optional:
                    continue
                if isinstance(node, ast.Import):
                    names = [a.name for a in node.names]
                elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                    names = [node.module]
                else:
                    continue
                for name in names:
                    top = name.split(".")[0]
                    if top not in sys.stdlib_module_names and top not in local and top != PACKAGE:
                        found.setdefault(top, set()).add(str(path.relative_to(ROOT)))
    return found


def ros_packages() -> set[str]:
    """Every exec/test dependency that package.xml declares."""
    root = ET.parse(ROOT / "package.xml").getroot()
    return {e.text.strip() for tag in ("exec_depend", "test_depend", "depend") for e in root.iter(tag)}


def pinned(path: Path) -> dict[str, str]:
    out = {}
    for line in path.read_text().splitlines():
        line = line.split("#")[0].strip()
        if line:
            name, sep, version = line.partition("==")
            assert sep and version, f"{path.name}: {line!r} is not pinned (name==version)"
            out[_norm(name)] = version
    return out


def install_requires() -> set[str]:
    """Distributions that the installed package requires, with those its extras bring in."""
    names: set[str] = set()
    for req in metadata.requires(PACKAGE) or []:
        m = re.match(r"([A-Za-z0-9_.\-]+)(\[([^\]]*)\])?", req)
        names.add(_norm(m.group(1)))
        for extra in filter(None, (m.group(3) or "").split(",")):
            for sub in metadata.requires(m.group(1)) or []:
                if re.search(rf"extra\s*==\s*['\"]{re.escape(extra.strip())}['\"]", sub):
                    names.add(_norm(re.match(r"[A-Za-z0-9_.\-]+", sub).group(0)))
    return names


@cache
def _top_level_distributions() -> dict[str, list[str]]:
    return metadata.packages_distributions()  # a scan of every installed distribution: once


def distributions_of(module: str) -> set[str]:
    return {_norm(d) for d in _top_level_distributions().get(module, [])}


def test_every_package_import_is_a_runtime_requirement_or_a_ros_package():
    runtime, ros = install_requires(), ros_packages()
    missing = {}
    for module, files in third_party_imports(PACKAGE).items():
        if module in ros:
            continue
        dists = distributions_of(module)
        if not dists & runtime:
            missing[module] = (sorted(dists) or ["not installed"], sorted(files)[:3])
    assert not missing, f"imported by the package but not in install_requires (setup.py) nor package.xml: {missing}"


def test_runtime_requirements_are_pinned_and_declared_in_package_xml():
    pins, keys = pinned(ROOT / "requirements.txt"), ros_packages()
    for dist in install_requires():
        assert dist in pins, f"{dist} (install_requires) is not pinned in requirements.txt"
        name = ROSDEP_NAMES.get(dist, dist)
        assert keys & {name, f"python3-{name}", f"python3-{name}-pip"}, f"{dist}: no exec_depend in package.xml"


def test_every_test_and_benchmark_import_is_pinned_or_a_ros_package():
    pins = {**pinned(ROOT / "requirements.txt"), **pinned(ROOT / "requirements-dev.txt")}
    ros = ros_packages()
    missing = {}
    for module, files in third_party_imports("test", "bench", "launch").items():
        if module in ros:
            continue
        dists = distributions_of(module)
        if not dists or not dists <= set(pins):
            missing[module] = (sorted(dists) or ["not installed"], sorted(files)[:3])
    assert not missing, f"imported by tests or benchmarks, pinned nowhere and not in package.xml: {missing}"


def test_the_two_requirement_files_are_pinned_and_disjoint():
    runtime, dev = pinned(ROOT / "requirements.txt"), pinned(ROOT / "requirements-dev.txt")
    assert not set(runtime) & set(dev), sorted(set(runtime) & set(dev))
    assert "pytest" in dev and "pytest" not in runtime

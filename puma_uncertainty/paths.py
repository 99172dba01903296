"""Where the package's installed data (config, urdf, launch) lives."""
from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import yaml

PACKAGE = "puma_uncertainty"


def share_dir() -> Path:
    """share/puma_uncertainty of the install: from the ament index, else beside the interpreter.

    The fallback covers a venv whose prefix is not (yet) on AMENT_PREFIX_PATH, and a
    source checkout (tests run from the repository before installing).
    """
    try:  # the ament index (optional: ROS-free installs and source checkouts have none)
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

        try:
            return Path(get_package_share_directory(PACKAGE))
        except (PackageNotFoundError, OSError):  # OSError: AMENT_PREFIX_PATH is not set
            pass
    except ImportError:
        pass
    installed = Path(sys.prefix) / "share" / PACKAGE
    if (installed / "package.xml").exists():
        return installed
    source = Path(__file__).resolve().parent.parent
    if (source / "package.xml").exists():
        return source
    raise FileNotFoundError(f"cannot find share/{PACKAGE}: not in the ament index, {installed} or {source}")


def config_file(name: str) -> Path:
    """A file of share/puma_uncertainty/config, which must exist."""
    path = share_dir() / "config" / name
    if not path.is_file():
        raise FileNotFoundError(f"config file {name!r} not found at {path}")
    return path


def urdf_file(name: str = "puma560.urdf") -> Path:
    """A file of share/puma_uncertainty/urdf, which must exist."""
    path = share_dir() / "urdf" / name
    if not path.is_file():
        raise FileNotFoundError(f"URDF {name!r} not found at {path}")
    return path


def node_params_file(name: str) -> Path | None:
    """The installed parameter file of node ``name`` (share/puma_uncertainty/config/<name>.yaml), None without one."""
    try:
        path = share_dir() / "config" / f"{name}.yaml"
    except FileNotFoundError:
        return None
    return path if path.is_file() else None


def read_params_file(path: Path | None, node: str) -> dict[str, Any]:
    """The ``ros__parameters`` of ``node`` in a ROS 2 parameter file (``/**`` too)."""
    if path is None:
        return {}
    data = yaml.safe_load(path.read_text()) or {}
    params: dict[str, Any] = {}
    for key in ("/**", node, f"/{node}"):
        section = data.get(key)
        if isinstance(section, dict):
            params.update(section.get("ros__parameters") or {})
    return params

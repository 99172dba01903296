"""The Foxglove layout shipped for the results bags (config/foxglove_layout.json): its checks (ROS-free).

A Foxglove layout is a JSON object: ``configById`` (panel id ``"<Type>!<name>"`` -> that panel's
settings), ``layout`` (the mosaic: a panel id, or ``{"direction": "row"|"column", "first",
"second", "splitPercentage"}``), ``globalVariables``, ``userNodes``, ``playbackConfig``.
:func:`check_layout` checks that shape (every panel placed once, nothing placed that is not
configured); :func:`layout_topics` lists the topics the panels read: the 3-D panels' ``topics``,
the plots' ``paths``, the ``path`` of indicators and the ``topicPath`` of tables and raw-message
panels (a message path is ``/topic.field...``); :func:`layout_frames` the coordinate frames they
name: a 3-D panel's ``followTf``, its layers' ``frameId`` and the frames of its ``transforms``
settings (``"frame:<id>"``).  A 3-D panel poses a URDF's links from the transform tree (``/tf``,
``/tf_static``), which it reads whatever its ``topics`` say.
"""
from __future__ import annotations

import json
import os
import re
from pathlib import Path
from typing import Any

from puma_uncertainty.paths import config_file

__all__ = ["LAYOUT_NAME", "PANEL_TYPES", "check_layout", "layout_frames", "layout_topics", "load_layout",
           "missing_topics"]

LAYOUT_NAME = "foxglove_layout.json"
PANEL_TYPES = ("3D", "Plot", "Indicator", "Table", "RawMessages")
"""the panel types this layout uses (Foxglove's ids)"""
_PANEL_ID = re.compile(r"^([A-Za-z0-9]+)!([A-Za-z0-9_]+)$")


def load_layout(path: str | os.PathLike[str] | None = None) -> dict[str, Any]:
    """The layout at ``path`` (default: the shipped one), checked (:func:`check_layout`)."""
    file = Path(path) if path is not None else config_file(LAYOUT_NAME)
    try:
        layout = json.loads(file.read_text())
    except json.JSONDecodeError as error:
        raise ValueError(f"layout {str(file)!r}: not JSON ({error})") from None
    check_layout(layout)
    return layout


def _leaves(node: Any, where: str) -> list[str]:
    if isinstance(node, str):
        return [node]
    if not isinstance(node, dict) or set(node) - {"direction", "first", "second", "splitPercentage"}:
        raise ValueError(f"layout at {where}: expected a panel id or a split, got {node!r}")
    if node.get("direction") not in ("row", "column") or "first" not in node or "second" not in node:
        raise ValueError(f"layout at {where}: a split needs direction row|column, first and second")
    split = node.get("splitPercentage", 50)
    if not isinstance(split, (int, float)) or not 0 <= split <= 100:
        raise ValueError(f"layout at {where}: splitPercentage={split!r} must be within 0 ... 100")
    return _leaves(node["first"], where + ".first") + _leaves(node["second"], where + ".second")


def check_layout(layout: Any) -> None:
    """ValueError naming the first thing that is not a Foxglove layout of :data:`PANEL_TYPES` panels."""
    if not isinstance(layout, dict):
        raise ValueError(f"layout: expected a JSON object, got {type(layout).__name__}")
    for key, kind in (("configById", dict), ("globalVariables", dict), ("userNodes", dict),
                      ("playbackConfig", dict), ("layout", (str, dict))):
        if not isinstance(layout.get(key), kind):
            raise ValueError(f"layout: {key!r} missing or not a JSON {'object' if kind is dict else 'mosaic'}")
    panels = layout["configById"]
    for panel, config in panels.items():
        match = _PANEL_ID.match(panel)
        if match is None or match.group(1) not in PANEL_TYPES:
            raise ValueError(f"layout: panel id {panel!r} is not '<{'|'.join(PANEL_TYPES)}>!<name>'")
        if not isinstance(config, dict):
            raise ValueError(f"layout: the settings of {panel!r} are not a JSON object")
    placed = _leaves(layout["layout"], "layout")
    twice = sorted({p for p in placed if placed.count(p) > 1})
    unknown = sorted(set(placed) - set(panels))
    unplaced = sorted(set(panels) - set(placed))
    for problem, names in (("placed twice", twice), ("placed but not configured", unknown),
                           ("configured but not placed", unplaced)):
        if names:
            raise ValueError(f"layout: panels {problem}: {', '.join(names)}")


def _topic_of(path: str) -> str:
    """The topic of a message path ``/topic.field[0]...`` (its part before the first '.')."""
    topic = path.split(".", 1)[0]
    if not topic.startswith("/"):
        raise ValueError(f"message path {path!r}: expected '/topic.field...'")
    return topic


def layout_topics(layout: dict[str, Any]) -> set[str]:
    """Every topic a panel of ``layout`` reads (module docstring)."""
    topics: set[str] = set()
    for panel, config in layout["configById"].items():
        kind = panel.split("!", 1)[0]
        if kind == "3D":
            topics |= set(config.get("topics", {}))
        elif kind == "Plot":
            topics |= {_topic_of(p["value"]) for p in config.get("paths", [])}
        elif kind == "Indicator":
            topics.add(_topic_of(config["path"]))
        else:
            topics.add(_topic_of(config["topicPath"]))
    return topics


def layout_frames(layout: dict[str, Any]) -> set[str]:
    """Every coordinate frame a 3-D panel of ``layout`` names (module docstring)."""
    frames: set[str] = set()
    for panel, config in layout["configById"].items():
        if panel.split("!", 1)[0] != "3D":
            continue
        if config.get("followTf"):
            frames.add(config["followTf"])
        frames |= {layer["frameId"] for layer in config.get("layers", {}).values() if layer.get("frameId")}
        frames |= {key.split(":", 1)[1] for key in config.get("transforms", {}) if key.startswith("frame:")}
    return frames


def missing_topics(layout: dict[str, Any], bag_topics: dict[str, tuple[str, int]]) -> set[str]:
    """The layout's topics with no message in a bag (``bag.reader.topics``: topic -> (type, count))."""
    return {t for t in layout_topics(layout) if bag_topics.get(t, ("", 0))[1] <= 0}

"""The paper's peg-in-hole setting (Fig 8) and a geometry of this project's own.

Paper values: sigma = 0.1 (initial std, our ``sigma_0``), sigma^m = 0.03 added unsquared to a
variance, i.e. ``sigma_m = sqrt(0.03)`` in this project's convention, v = 1, dt = 1, N = 200
Monte-Carlo points.  The paper gives neither the geometry nor mu; these are ours:

* ``notch`` (Fig 8's spirit): a block whose top face y = 0 has a rectangular hole 0.8 wide and
  1.0 deep; the goal edge is the bottom of the hole; the start A = (-1.2, 1.5) is above-left.
* ``pocket`` (ours): a non-convex block with an overhanging lip; the goal is the back wall of
  the pocket under the lip, invisible from A = (-2.0, 1.6): heading straight at it hits the lip.

Both use mu = 0.6 (friction cone half-angle atan(0.6) = 31 degrees).
"""
from __future__ import annotations

import copy
import math
from typing import Any

from puma_uncertainty.peg_in_hole.geometry import Scene
from puma_uncertainty.peg_in_hole.trials import PegModel

PAPER_N = 200
"""The paper's sample count N of eq. 13 (Fig. 8's estimator)."""
PAPER_MU = 0.6
PAPER_MODEL = PegModel(sigma_0=0.1, sigma_m=math.sqrt(0.03), v=1.0, dt=1.0, mu=PAPER_MU)

NOTCH: dict[str, Any] = {
    "name": "notch",
    "bounds": [-3.0, 3.0, -2.5, 2.5],
    "obstacles": [[[-3.0, -2.0], [3.0, -2.0], [3.0, 0.0], [0.4, 0.0], [0.4, -1.0], [-0.4, -1.0],
                   [-0.4, 0.0], [-3.0, 0.0]]],
    "goal": [[-0.4, -1.0], [0.4, -1.0]],
    "start": [-1.2, 1.5],
}

POCKET: dict[str, Any] = {
    "name": "pocket",
    "bounds": [-3.0, 3.0, -1.5, 3.0],
    "obstacles": [[[-3.0, -1.0], [3.0, -1.0], [3.0, 1.2], [-0.6, 1.2], [-0.6, 0.8], [1.0, 0.8],
                   [1.0, 0.0], [-3.0, 0.0]]],
    "goal": [[1.0, 0.0], [1.0, 0.8]],
    "start": [-2.0, 1.6],
}

CONFIGS: dict[str, dict[str, Any]] = {"notch": NOTCH, "pocket": POCKET}


def config(name: str) -> dict[str, Any]:
    """A deep copy of a named geometry config (``notch`` or ``pocket``)."""
    if name not in CONFIGS:
        raise ValueError(f"geometry={name!r}: expected one of {', '.join(CONFIGS)}")
    return copy.deepcopy(CONFIGS[name])


def scene(name: str = "notch") -> Scene:
    return Scene.from_config(config(name))

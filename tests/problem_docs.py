"""Valid problem documents for the loader tests, and :func:`with_entry` to change one entry of a copy."""
from __future__ import annotations

import copy
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
MSD = yaml.safe_load((ROOT / "problems" / "msd.yaml").read_text())  # plant.type backward_euler, inline layers
REN = yaml.safe_load((ROOT / "problems" / "ren_demo.yaml").read_text())  # controller.type ren
EXPLICIT = {
    "name": "lin", "states": ["x1", "x2"], "inputs": ["u"],
    "plant": {"type": "explicit", "dynamics": ["x1 + 0.1*x2", "1.05*x2 + 0.1*u"], "input_saturation": [-1, 1]},
    "controller": {"layers": [{"W": [[-1.0, -2.0]], "b": [0.0], "activation": "identity"}]},
    "analysis": {"method": "local", "region": ["1 - x1^2 - x2^2"], "box": [[-2, 2], [-2, 2]]},
}
DELETE = object()


def with_entry(base: dict, path: tuple | list, value) -> dict:
    """A deep copy of ``base`` with the entry at ``path`` set to ``value`` (removed for :data:`DELETE`); missing
    mappings on the way are created."""
    doc = copy.deepcopy(base)
    node = doc
    for key in path[:-1]:
        node = node[key] if isinstance(node, list) else node.setdefault(key, {})
    if value is DELETE:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return doc

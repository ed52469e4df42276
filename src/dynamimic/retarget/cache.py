"""Retargeting results cached by input content, so that editing a task and running again does not
retarget again.

The key is a SHA-256 of everything the result depends on: the mocap file's bytes, the options (BVH
scale), the robot YAML and URDF, and the source of the mocap readers and the retargeting itself (a
code change invalidates the cache). The cache lives in $DYNAMIMIC_CACHE, else
$XDG_CACHE_HOME/dynamimic, else ~/.cache/dynamimic; an entry is written atomically, and one that cannot
be read is recomputed.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

from ..io import write_json
from ..mocap.bodies import BodyTrajectories
from ..robot.model import RobotModel
from .solver import ReferenceMotion, retarget

_CODE_DIRS = [Path(__file__).parent, Path(__file__).parent.parent / "mocap"]


def cache_root() -> Path:
    if os.environ.get("DYNAMIMIC_CACHE"):
        return Path(os.environ["DYNAMIMIC_CACHE"])
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "dynamimic"


def retarget_key(mocap: Path, bvh_scale: float | None, robot: RobotModel) -> str:
    h = hashlib.sha256()
    for part in (mocap.read_bytes(), repr(bvh_scale).encode(), Path(robot.source).read_bytes(),
                 robot.urdf_path.read_bytes()):
        h.update(hashlib.sha256(part).digest())
    for folder in _CODE_DIRS:
        for source in sorted(folder.glob("*.py")):
            h.update(source.name.encode())
            h.update(hashlib.sha256(source.read_bytes()).digest())
    return h.hexdigest()[:32]


def cached_retarget(bodies: BodyTrajectories, robot: RobotModel, mocap: Path,
                    bvh_scale: float | None) -> tuple[ReferenceMotion, dict, bool]:
    """(reference, report, hit): from the cache when an entry for these inputs exists."""
    entry = cache_root() / "retarget" / retarget_key(mocap, bvh_scale, robot)
    try:
        reference = ReferenceMotion.load(entry / "reference.npz")
        report = json.loads((entry / "retarget.json").read_text())
        return reference, report, True
    except (OSError, ValueError):
        pass
    reference, report = retarget(bodies, robot)
    entry.mkdir(parents=True, exist_ok=True)
    reference.save(entry / "reference.npz")
    write_json(entry / "retarget.json", report)
    return reference, report, False

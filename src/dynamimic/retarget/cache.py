"""Retargeting results cached by input content, so that editing a task and running again does not
retarget again.

The key is a SHA-256 of everything the result depends on: the mocap file's bytes, the options (BVH
scale), the robot YAML and URDF, and the source of the mocap readers and the retargeting itself (a
code change invalidates the cache). The cache lives in $DYNAMIMIC_CACHE, else
$XDG_CACHE_HOME/dynamimic, else ~/.cache/dynamimic; an entry is written atomically, and one that cannot
be read, or whose digest does not match its files, is recomputed (said on stderr).
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
from pathlib import Path

from ..errors import InputError
from ..io import probe_writable, write_json, write_text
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
    """(reference, report, hit): from the cache when a whole entry for these inputs exists (its digest,
    written last, matches its reference.npz); a damaged entry is said on stderr and recomputed."""
    root = usable_cache_root()
    entry = root / "retarget" / retarget_key(mocap, bvh_scale, robot)
    if entry.is_dir():
        cached = _read_entry(entry)
        if cached is not None:
            return (*cached, True)
        print(f"dynamimic: the cache entry {entry} is damaged or incomplete; retargeting again", file=sys.stderr)
    reference, report = retarget(bodies, robot)
    entry.mkdir(parents=True, exist_ok=True)
    reference.save(entry / "reference.npz")
    write_json(entry / "retarget.json", report)
    write_text(entry / DIGEST, _digest(entry))
    return reference, report, False


DIGEST = "entry.sha256"   # SHA-256 of reference.npz and retarget.json, written once both are


def _digest(entry: Path) -> str:
    h = hashlib.sha256()
    for name in ("reference.npz", "retarget.json"):
        h.update(hashlib.sha256((entry / name).read_bytes()).digest())
    return h.hexdigest()


def _read_entry(entry: Path) -> tuple[ReferenceMotion, dict] | None:
    try:
        if (entry / DIGEST).read_text().strip() != _digest(entry):
            return None
        return ReferenceMotion.load(entry / "reference.npz"), json.loads((entry / "retarget.json").read_text())
    except (OSError, ValueError):   # (InputError is a ValueError)
        return None


def usable_cache_root() -> Path:
    """cache_root(), or an InputError naming the variable that put it where no folder can be."""
    root = cache_root()
    variable = "DYNAMIMIC_CACHE" if os.environ.get("DYNAMIMIC_CACHE") else \
        "XDG_CACHE_HOME" if os.environ.get("XDG_CACHE_HOME") else "HOME"
    try:
        (root / "retarget").mkdir(parents=True, exist_ok=True)
        probe_writable(root / "retarget")
    except OSError as e:
        raise InputError(f"{variable} (the retargeting cache {root})", f"not a folder this user can write in: "
                         f"{e.strerror}; point {variable} elsewhere") from None
    return root

"""Pick the reader from the file's extension."""

from __future__ import annotations

from pathlib import Path

from ..errors import InputError
from .bodies import BodyTrajectories
from .bvh import read_bvh
from .csv6d import read_csv6d


def load_mocap(path: str | Path, bvh_scale: float | None = None) -> BodyTrajectories:
    path = Path(path)
    if path.is_dir():
        raise InputError(str(path), "is a folder; a mocap file (.bvh or .csv) was expected")
    if not path.is_file():
        raise InputError(str(path), "no such mocap file")
    suffix = path.suffix.lower()
    if suffix == ".bvh":
        return read_bvh(path, scale=bvh_scale)
    if suffix == ".csv":
        return read_csv6d(path)
    raise InputError(str(path), f"unknown mocap format {suffix!r}; expected .bvh or .csv (6D bodies)")

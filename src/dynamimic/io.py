"""Output files that never look complete when they are not: write to a temporary name, then rename."""

from __future__ import annotations

import json
import os
import tempfile
import zipfile
import zlib
from pathlib import Path

import numpy as np


def write_json(path: Path, obj: dict) -> None:
    write_text(path, json.dumps(obj, indent=2) + "\n")


def write_text(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".partial")
    tmp.write_text(text)
    os.replace(tmp, path)


def write_npz(path: Path, **arrays) -> None:
    for name, value in arrays.items():
        a = np.asarray(value)
        if a.dtype.kind == "f" and not np.all(np.isfinite(a)):
            raise FloatingPointError(f"refusing to write {path}: {name} contains NaN or inf")
    tmp = path.with_name(path.name + ".partial.npz")
    np.savez(tmp, **arrays)
    os.replace(tmp, path)


def check_output_folder(path: Path, option: str = "-o") -> Path:
    """`path` if a run can write its outputs there, else an InputError naming the option, before any
    work: not empty (`-o ""` would be the current folder), not a file, under a folder (not a file) that
    this user may write in. Nothing is created."""
    from .errors import InputError

    if str(path).strip() == "" or str(path) == ".":
        raise InputError(option, "an output folder is needed (the current folder is not taken by accident: "
                                 "give its name)")
    if path.exists() and not path.is_dir():
        raise InputError(f"{option} {path}", "is a file; an output folder was expected")
    existing = path
    while not existing.exists():
        existing = existing.parent
    if not existing.is_dir():
        raise InputError(f"{option} {path}", f"{existing} is a file, so no folder can be made under it")
    try:   # (a probe file, gone once closed: permissions alone miss read-only mounts and /proc)
        with tempfile.TemporaryFile(dir=existing):
            pass
    except OSError as e:
        raise InputError(f"{option} {path}", f"cannot write in {existing}: {e.strerror}") from None
    return path


def read_npz(path: Path, what: str, keys: tuple[str, ...], optional: tuple[str, ...] = ()) -> dict[str, np.ndarray]:
    """The arrays `keys` (and those of `optional` that are there) of an .npz; an InputError naming the
    file where it cannot be read (missing, truncated, not a zip) or lacks one of `keys`."""
    from .errors import InputError

    try:
        with np.load(path) as z:
            missing = [k for k in keys if k not in z.files]
            if missing:
                raise InputError(str(path), f"not a {what}: missing {', '.join(missing)}")
            return {k: z[k] for k in (*keys, *(k for k in optional if k in z.files))}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, zlib.error) as e:
        raise InputError(str(path), f"cannot read a {what} (truncated or not one?): {e}") from None

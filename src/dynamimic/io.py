"""Output files that never look complete when they are not: write to a temporary name, then rename; a
run's folder staged and moved in whole (run_folder); reads of the project's files that fail with the
file's name."""

from __future__ import annotations

import fcntl
import json
import os
import shutil
import tempfile
import zipfile
import zlib
from contextlib import contextmanager, suppress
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
    try:
        probe_writable(existing)
    except OSError as e:
        raise InputError(f"{option} {path}", f"cannot write in {existing}: {e.strerror}") from None
    return path


def probe_writable(folder: Path) -> None:
    """An OSError unless this user can create a file in `folder`: a probe file, gone once closed
    (permissions alone miss read-only mounts and /proc)."""
    with tempfile.TemporaryFile(dir=folder):
        pass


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


RUN_OUTPUTS = ("reference.npz", "retarget.json", "motion.npz", "baseline", "plots", "report.html", "metrics.json")


@contextmanager
def run_folder(out: Path, option: str = "-o"):
    """A run's outputs staged beside `out` and moved in once all are written: yields the staging
    folder. A finished `out` is whole: its run outputs (RUN_OUTPUTS) are replaced, none of an earlier
    run survives, and metrics.json comes last (a folder without it is a run cut short). A second run
    into the same `out` is refused while this one holds its lock (released when the process ends, even
    killed). Whatever happens before the move (bad input, a fall, Ctrl-C) leaves `out` as it was and no
    staging or lock file behind."""
    from .errors import InputError

    created = [p for p in (out.parent, *out.parent.parents) if not p.exists()]
    out.parent.mkdir(parents=True, exist_ok=True)
    lock_path = out.parent / f".{out.name}.lock"
    lock = open(lock_path, "a")
    try:
        fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        lock.close()
        raise InputError(f"{option} {out}", "another dynamimic run is writing there now (its lock: "
                         f"{lock_path}); wait for it or choose another folder") from None
    staging = out.parent / f".{out.name}.partial"
    committed = False
    try:
        shutil.rmtree(staging, ignore_errors=True)
        staging.mkdir()
        yield staging
        _move_in(staging, out)
        committed = True
    finally:
        shutil.rmtree(staging, ignore_errors=True)
        lock_path.unlink(missing_ok=True)
        lock.close()
        if not committed:
            for folder in created:   # (the innermost first)
                with suppress(OSError):
                    folder.rmdir()


def _move_in(staging: Path, out: Path) -> None:
    out.mkdir(exist_ok=True)
    (out / "metrics.json").unlink(missing_ok=True)   # (out is incomplete from here to the last rename)
    for name in RUN_OUTPUTS:
        old = out / name
        if old.is_dir():
            shutil.rmtree(old)
        elif old.exists():
            old.unlink()
    for item in sorted(staging.iterdir(), key=lambda p: p.name == "metrics.json"):
        os.replace(item, out / item.name)

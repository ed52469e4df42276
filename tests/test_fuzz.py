"""Seeded random mutations of a BVH and a 6D CSV clip: each mutant reads, or fails with the one-line
InputError that names the file; never another exception."""

from __future__ import annotations

import random

import numpy as np
import pytest

from dynamimic.errors import InputError
from dynamimic.mocap import load_mocap, write_csv6d

MUTANTS = 250


def small_clip(demo_bvh, frames: int = 40) -> str:
    """The demo dance's hierarchy and its first frames (fast to read, the same shape of file)."""
    text = demo_bvh.read_text()
    head, motion = text.split("MOTION\n", 1)
    lines = motion.splitlines()
    frame_time = lines[1]
    return head + f"MOTION\nFrames: {frames}\n{frame_time}\n" + "\n".join(lines[2:2 + frames]) + "\n"


def mutate(text: str, rng: random.Random) -> bytes:
    data = bytearray(text.encode())
    lines = text.splitlines(keepends=True)
    kind = rng.randrange(7)
    if kind == 0:   # bit flips
        for _ in range(rng.randint(1, 4)):
            i = rng.randrange(len(data))
            data[i] ^= 1 << rng.randrange(8)
        return bytes(data)
    if kind == 1:   # a line deleted
        del lines[rng.randrange(len(lines))]
    elif kind == 2:   # a line duplicated
        i = rng.randrange(len(lines))
        lines.insert(i, lines[i])
    elif kind == 3:   # truncated
        return bytes(data[:rng.randrange(len(data))])
    elif kind == 4:   # a digit changed
        digits = [i for i, c in enumerate(text) if c.isdigit()]
        i = rng.choice(digits)
        return (text[:i] + rng.choice("0123456789-.e") + text[i + 1:]).encode()
    elif kind == 5:   # a header number (BVH), a sample's time (CSV)
        odd = rng.choice(["0", "-1", "1", "3", "1e9", "1e-9", "nan", "inf", "2.5", ""])
        label = rng.choice(["Frames:", "Frame Time:"])
        headers = [k for k, line in enumerate(lines) if line.startswith(label)]
        if headers:
            lines[headers[0]] = f"{label} {odd}\n"
        else:
            i = rng.randrange(1, len(lines))
            lines[i] = odd + lines[i][lines[i].find(","):]
    else:   # two lines swapped
        i, j = rng.randrange(len(lines)), rng.randrange(len(lines))
        lines[i], lines[j] = lines[j], lines[i]
    return "".join(lines).encode()


@pytest.mark.parametrize("kind", ["bvh", "csv"])
def test_mutated_clips_read_or_name_the_file(tmp_path, demo_bvh, kind):
    clip = small_clip(demo_bvh)
    if kind == "csv":
        source = tmp_path / "small.bvh"
        source.write_text(clip)
        bodies = load_mocap(source)
        write_csv6d(tmp_path / "small.csv", bodies)
        lines = (tmp_path / "small.csv").read_text().splitlines(keepends=True)
        clip = "".join(lines[:1 + 6 * len(bodies.names)])   # (the calibration rows and 5 samples)
    rng = random.Random(7)
    outcomes = {"read": 0, "refused": 0}
    for n in range(MUTANTS):
        path = tmp_path / f"mutant_{n}.{kind}"
        path.write_bytes(mutate(clip, rng))
        try:
            bodies = load_mocap(path)
        except InputError as e:
            assert str(path) in str(e) and "\n" not in str(e)
            outcomes["refused"] += 1
            continue
        assert np.all(np.isfinite(bodies.poses)) and bodies.frames >= 1
        outcomes["read"] += 1
    assert outcomes["read"] > 0 and outcomes["refused"] > 0, outcomes

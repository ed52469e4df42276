"""BVH reader: forward kinematics against hand computation, units, axes, T-pose, malformed files."""

from __future__ import annotations

import numpy as np
import pytest

from dynamimic.errors import InputError
from dynamimic.mocap import read_bvh

SMALL = """HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation
  JOINT Chest
  {
    OFFSET 0 10 0
    CHANNELS 3 Xrotation Yrotation Zrotation
    End Site
    {
      OFFSET 5 0 0
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.01
1 2 3 90 0 0 0 0 0
0 0 0 0 0 0 90 0 90
"""


def write(tmp_path, text, name="clip.bvh"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_forward_kinematics_matches_hand_computation(tmp_path):
    bodies = read_bvh(write(tmp_path, SMALL), scale=0.01, tpose_frame0=False)
    assert bodies.fs == pytest.approx(100.0)
    assert bodies.names == ["Hips", "Chest", "Chest_End"]
    # Frame 0, file axes (Y up): root at (1,2,3) cm, Rz(90) turns the chest offset (0,10,0) to (-10,0,0);
    # the end site (5,0,0) turns to (0,5,0). Z-up world = (z, x, y) of the file's (x, y, z).
    to_world = lambda p: np.array([p[2], p[0], p[1]]) * 0.01
    np.testing.assert_allclose(bodies.position("Hips")[0], to_world([1, 2, 3]), atol=1e-12)
    np.testing.assert_allclose(bodies.position("Chest")[0], to_world([1 - 10, 2, 3]), atol=1e-12)
    np.testing.assert_allclose(bodies.position("Chest_End")[0], to_world([1 - 10, 2 + 5, 3]), atol=1e-12)
    # Frame 1: chest channels X=90 then Z=90 (intrinsic, in channel order): R = Rx(90) Rz(90), so the
    # end site offset (5,0,0) -> Rz: (0,5,0) -> Rx: (0,0,5).
    np.testing.assert_allclose(bodies.position("Chest_End")[1], to_world([0, 10, 5]), atol=1e-12)


def test_cmu_units_axes_and_tpose(require_clip):
    bodies = read_bvh(require_clip("cmu_07_06_walk.bvh"))
    assert bodies.calibration_poses is not None  # the cgspeed T-pose frame 0 is detected...
    assert bodies.frames == 417                   # ...and removed from the 418 frames
    hips = bodies.position("Hips")
    assert 0.85 < np.median(hips[:, 2]) < 1.05     # metres, Z up
    speed = np.linalg.norm(hips[-1, :2] - hips[0, :2]) / (bodies.frames / bodies.fs)
    assert 1.0 < speed < 1.4                       # a 1.2 m/s walk


@pytest.fixture
def require_clip():
    from conftest import require_shared_data

    def get(name):
        return require_shared_data() / name

    return get


MALFORMED = {
    "truncated MOTION": (SMALL.replace("Frames: 2", "Frames: 3"), ":20", "truncated"),
    "wrong channel count": (SMALL.replace("1 2 3 90 0 0 0 0 0", "1 2 3 90 0 0 0 0"), ":19", "expected 9 numbers, found 8"),
    "unknown channel": (SMALL.replace("Xrotation Yrotation Zrotation", "Xrotation Wrotation Zrotation"), ":9", "unknown channel 'Wrotation'"),
    "non-numeric value": (SMALL.replace("1 2 3 90", "1 two 3 90"), ":19", "'two', expected a number"),
    "zero frame time": (SMALL.replace("Frame Time: 0.01", "Frame Time: 0"), ":18", "expected 0.0001 to 1 s"),
    "a frame time of 1e6 s": (SMALL.replace("Frame Time: 0.01", "Frame Time: 1e6"), ":18", "expected 0.0001 to 1 s"),
    "a trillion frames": (SMALL.replace("Frames: 2", "Frames: 1000000000000"), ":17", "expected 2 to 1000000"),
    "a root at 1e300": (SMALL.replace("1 2 3 90", "1e300 2 3 90"), ":19", "at most 1e+06 in size"),
    "a joint twice": (SMALL.replace("JOINT Chest", "JOINT Hips"), ":6", "declared twice (first at line 2)"),
    "NaN value": (SMALL.replace("0 0 0 0 0 0 90 0 90", "0 0 0 nan 0 0 90 0 90"), ":20", "finite number"),
    "no MOTION": (SMALL.split("MOTION")[0], "", "no MOTION"),
    "unbalanced braces": (SMALL.replace("  }\n}\nMOTION", "  }\nMOTION"), "", "closed"),
}


@pytest.mark.parametrize("case", sorted(MALFORMED))
def test_malformed_files_name_file_and_line(tmp_path, case):
    text, line, expected = MALFORMED[case]
    path = write(tmp_path, text)
    with pytest.raises(InputError) as err:
        read_bvh(path, scale=0.01)
    message = str(err.value)
    assert str(path) + line in message
    assert expected in message


def test_a_byte_order_mark_and_crlf_line_ends_read_as_the_plain_file(tmp_path):
    plain, marked = tmp_path / "plain.bvh", tmp_path / "marked.bvh"
    plain.write_text(SMALL)
    marked.write_bytes(b"\xef\xbb\xbf" + SMALL.replace("\n", "\r\n").encode())
    a, b = read_bvh(plain, scale=0.01, tpose_frame0=False), read_bvh(marked, scale=0.01, tpose_frame0=False)
    assert a.names == b.names and np.array_equal(a.poses, b.poses)

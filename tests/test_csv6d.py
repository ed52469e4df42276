"""6D-body CSV reader: round trip with the writer, and clear errors."""

from __future__ import annotations

import numpy as np
import pytest

from dynamimic.errors import InputError
from dynamimic.mocap import read_bvh, read_csv6d, write_csv6d


def test_round_trip_keeps_poses_and_calibration(tmp_path, demo_bvh):
    bodies = read_bvh(demo_bvh)
    path = tmp_path / "demo.csv"
    write_csv6d(path, bodies)
    back = read_csv6d(path)
    assert back.fs == pytest.approx(bodies.fs, rel=1e-6)
    assert sorted(back.names) == sorted(bodies.names)
    for name in ("Hips", "LeftHand", "RightFoot"):
        np.testing.assert_allclose(back.position(name), bodies.position(name), atol=1e-6)
        np.testing.assert_allclose(back.rotation(name), bodies.rotation(name), atol=1e-6)
    assert back.calibration_poses is not None


GOOD = "time,body,x,y,z,qx,qy,qz,qw\n0.0,Hips,0,0,1,0,0,0,1\n0.01,Hips,0,0,1,0,0,0,1\n0.02,Hips,0,0,1,0,0,0,1\n"
BAD = {
    "header": (GOOD.replace("qw", "w"), ":1", "header"),
    "field count": (GOOD.replace("0.01,Hips,0,0,1,0,0,0,1", "0.01,Hips,0,0,1,0,0,1"), ":3", "expected 9 fields"),
    "non-numeric": (GOOD.replace("0.01,Hips,0,0,1", "0.01,Hips,0,x,1"), ":3", "'y' is 'x'"),
    "nan": (GOOD.replace("0.02,Hips,0,0,1", "0.02,Hips,0,nan,1"), ":4", "finite"),
    "quaternion": (GOOD.replace("0.02,Hips,0,0,1,0,0,0,1", "0.02,Hips,0,0,1,0,0,0,2"), ":4", "quaternion norm"),
    "duplicate body": (GOOD + "0.02,Hips,0,0,1,0,0,0,1\n", ":5", "appears twice"),
    "uneven time": (GOOD.replace("0.02,", "0.05,"), "", "uniformly"),
    "time going back": (GOOD.replace("0.01,", "0.03,"), ":4", "time 0.02 comes after time 0.03"),
    "a position of 1e300": (GOOD.replace("0.01,Hips,0,0,1", "0.01,Hips,1e300,0,1"), ":3", "at most 1e+06"),
    "samples 10 s apart": (GOOD.replace("0.01,", "10,").replace("0.02,", "20,"), "", "expected 0.0001 to 1 s"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_malformed_csv(tmp_path, case):
    text, line, expected = BAD[case]
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(InputError) as err:
        read_csv6d(path)
    assert str(path) + line in str(err.value)
    assert expected in str(err.value)

"""Retargeting (paper §V) on the demo dance and on every shared CMU clip."""

from __future__ import annotations

import json

import numpy as np
import pinocchio as pin
import pytest

from conftest import CMU_CLIPS, require_shared_data
from dynamimic.mocap import load_mocap
from dynamimic.retarget import retarget

# Bounds measured on these clips (2026-12, Talos) with a margin; the reasons:
# * position error: the robot's kinematics differ from the human's (no clavicle, a 2-dof torso, a
#   short neck), so some mapped points cannot be matched exactly; 05_09 holds an arabesque with the
#   foot at 1.4 m, beyond Talos' hip range (p95 7.4 cm, max 21 cm).
# * joint steps: 0.35 rad in a frame at 120 Hz is ~40 rad/s, what the fastest human limb motion and
#   the remaining single-frame capture noise give; 05_09's arabesque drives the hip to its limits and
#   the solution changes branch there (1.05 rad measured).
BOUNDS = {  # clip: (position p95 m, position max m, rotation p95 deg, max joint step rad)
    "cmu_02_04_jump_balance.bvh": (0.06, 0.18, 22.0, 0.35),
    "cmu_05_02_dance.bvh": (0.09, 0.22, 22.0, 0.40),
    "cmu_05_09_dance.bvh": (0.09, 0.25, 22.0, 1.20),
    "cmu_05_12_dance.bvh": (0.08, 0.17, 13.0, 0.35),
    "cmu_07_06_walk.bvh": (0.06, 0.10, 10.0, 0.35),
}


def sole_min_height(robot, q_traj):
    data = robot.model.createData()
    lowest = np.inf
    for q in q_traj:
        pin.framesForwardKinematics(robot.model, data, q)
        for c in robot.contacts:
            M = data.oMf[c.frame_id]
            lowest = min(lowest, float((c.vertices @ M.rotation.T + M.translation)[:, 2].min()))
    return lowest


def check_reference(robot, ref, report):
    qa = ref.q[:, 7:]
    assert report["joint_limit_violations"] == 0
    assert np.all(qa >= robot.q_lower[7:]) and np.all(qa <= robot.q_upper[7:])
    assert np.all(np.isfinite(ref.q))
    np.testing.assert_allclose(np.linalg.norm(ref.q[:, 3:7], axis=1), 1.0, atol=1e-9)
    assert sole_min_height(robot, ref.q) > -0.01  # feet never below the floor by more than 1 cm


def test_demo_dance_is_tracked_closely(talos, demo_bvh):
    bodies = load_mocap(demo_bvh)
    ref, report = retarget(bodies, talos, progress=False)
    check_reference(talos, ref, report)
    assert report["calibration"] == "tpose-frame0"
    # The demo dancer's proportions are close to the robot's and it stays in range: tight bounds.
    assert report["position_error_m"]["p95"] < 0.03
    assert report["rotation_error_deg"]["p95"] < 2.0
    assert report["max_joint_step_rad"] < 0.1
    assert ref.contact.all()  # both feet stay planted in the demo
    # The knee bounce survives retargeting: the knee oscillates in the bounce window.
    knee = ref.q[:, 7 + talos.actuated_joint_names.index("leg_right_4_joint")]
    window = (ref.t > 1.5) & (ref.t < 3.5)
    assert np.ptp(knee[window]) > 0.1


@pytest.fixture(scope="module")
def cmu_results(talos):
    require_shared_data()
    from conftest import MOCAP_DIR

    return {clip: retarget(load_mocap(MOCAP_DIR / clip), talos, progress=False) for clip in CMU_CLIPS}


@pytest.mark.parametrize("clip", sorted(BOUNDS))
def test_cmu_clip_within_measured_bounds(talos, cmu_results, clip):
    if clip not in cmu_results:
        pytest.fail(f"{clip} missing from the shared clips")
    ref, report = cmu_results[clip]
    check_reference(talos, ref, report)
    p95, pmax, r95, step = BOUNDS[clip]
    assert report["position_error_m"]["p95"] < p95
    assert report["position_error_m"]["max"] < pmax
    assert report["rotation_error_deg"]["p95"] < r95
    assert report["max_joint_step_rad"] < step


def test_walk_contact_phases_alternate(cmu_results):
    ref, _ = cmu_results["cmu_07_06_walk.bvh"]
    left, right = ref.contact[:, 0], ref.contact[:, 1]
    assert 0.2 < left.mean() < 0.8 and 0.2 < right.mean() < 0.8
    assert (left | right).mean() > 0.9          # a walk always has a foot down (120 Hz, ~0.1 s phases)
    assert np.count_nonzero(np.diff(left.astype(int))) >= 4   # several steps of each foot


def test_cli_retarget_writes_reference_and_report(tmp_path, demo_bvh, talos):
    from dynamimic.cli import main

    assert main(["retarget", str(demo_bvh), "--robot", "talos", "-o", str(tmp_path)]) == 0
    with np.load(tmp_path / "reference.npz") as z:
        assert z["q"].shape[1] == 39 and z["contact"].shape == (len(z["t"]), 2)
        assert list(z["joint_names"]) == talos.actuated_joint_names
        assert float(z["fs"]) == pytest.approx(200.0)
    report = json.loads((tmp_path / "retarget.json").read_text())
    for key in ("frames", "fs", "compute_fps", "position_error_m", "rotation_error_deg",
                "joint_limit_violations", "max_joint_step_rad"):
        assert key in report
    assert set(report["position_error_m"]) == {"mean", "p95", "max"}


def test_cli_bad_input_is_a_clear_error(tmp_path, capsys):
    from dynamimic.cli import main

    bad = tmp_path / "bad.bvh"
    bad.write_text("HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0 0\n  CHANNELS 1 Qrotation\n}\nMOTION\n")
    assert main(["retarget", str(bad), "-o", str(tmp_path / "out")]) == 2
    assert f"{bad}:5" in capsys.readouterr().err
    assert not (tmp_path / "out" / "reference.npz").exists()


def test_a_damaged_cache_entry_is_recomputed_and_said(tmp_path, monkeypatch, capsys, demo_bvh, talos):
    """A truncated or shortened entry is never used: its digest (written last) does not match; the
    retargeting is done again, a line says so, and the entry is whole again."""
    from dynamimic.mocap import load_mocap
    from dynamimic.retarget.cache import cached_retarget, cache_root, retarget_key

    monkeypatch.setenv("DYNAMIMIC_CACHE", str(tmp_path / "cache"))
    bodies = load_mocap(demo_bvh)
    first, _, hit = cached_retarget(bodies, talos, demo_bvh, None)
    assert not hit
    entry = cache_root() / "retarget" / retarget_key(demo_bvh, None, talos)
    for damage in (lambda b: b[: len(b) // 2], lambda b: b[:-1] + bytes([b[-1] ^ 1])):
        data = (entry / "reference.npz").read_bytes()
        (entry / "reference.npz").write_bytes(damage(data))
        again, _, hit = cached_retarget(bodies, talos, demo_bvh, None)
        assert not hit and "damaged or incomplete" in capsys.readouterr().err
        assert np.array_equal(again.q, first.q)
    assert cached_retarget(bodies, talos, demo_bvh, None)[2]


def test_a_cache_where_no_folder_can_be_is_named_before_any_work(tmp_path, monkeypatch, capsys, demo_bvh):
    from dynamimic.cli import main

    a_file = tmp_path / "a_file"
    a_file.write_text("")
    monkeypatch.setenv("DYNAMIMIC_CACHE", str(a_file))
    assert main(["run", "--mocap", str(demo_bvh), "-o", str(tmp_path / "out")]) == 2
    assert "DYNAMIMIC_CACHE (the retargeting cache" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()

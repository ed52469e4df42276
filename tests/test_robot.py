"""The robot YAML: Talos as the issue describes it, and clear errors for bad YAML."""

from __future__ import annotations

import pinocchio as pin
import pytest

from dynamimic.errors import InputError
from dynamimic.robot import load_robot
from dynamimic.robot.model import ROBOTS_DIR


def test_talos_model(talos):
    assert (talos.nq, talos.nv) == (39, 38)
    assert sum(i.mass for i in talos.model.inertias) == pytest.approx(90.27, abs=0.05)
    assert [c.frame for c in talos.contacts] == ["left_sole_link", "right_sole_link"]
    assert set(talos.joint_groups) == {"left_leg", "right_leg", "torso", "left_arm", "right_arm", "head", "grippers"}
    # Every actuated joint is in exactly one group.
    grouped = sorted(j for js in talos.joint_groups.values() for j in js)
    assert grouped == sorted(talos.actuated_joint_names)
    # half_sitting from the SRDF: soles flat on the floor.
    data = talos.model.createData()
    pin.framesForwardKinematics(talos.model, data, talos.q_reference)
    for c in talos.contacts:
        assert abs(data.oMf[c.frame_id].translation[2]) < 2e-3


def bad_yaml(tmp_path, transform):
    text = transform((ROBOTS_DIR / "talos.yaml").read_text())
    text = text.replace("example-robot-data/", "EXAMPLE/")  # keep package paths resolvable from tmp
    path = tmp_path / "robot.yaml"
    path.write_text(text.replace("EXAMPLE/", "example-robot-data/"))
    load_robot.cache_clear()
    return path


@pytest.mark.parametrize("transform, expected", [
    (lambda t: t + "\nextra_key: 1\n", ":70: extra_key: unknown key"),
    (lambda t: t.replace("frame: left_sole_link\n", "frame: left_foot_nope\n"),
     ":36: contacts.soles[0].frame: 'left_foot_nope' is not a frame"),
    (lambda t: t.replace("    - frame: left_sole_link\n", "    - frmae: left_sole_link\n"),
     ":36: contacts.soles[0].frmae: unknown key"),
    (lambda t: t.replace("torso: [torso_1_joint", "torso: [torso_9_joint"), ":44: joint_groups.torso[0]: 'torso_9_joint'"),
    (lambda t: t.replace("parent: LeftForeArm", "parent: LeftElbow"), "mocap_map[11].parent: 'LeftElbow' is not a mapped"),
    (lambda t: t.replace("{body: Head,", "{bdy: Head,"), "mocap_map[2].bdy: unknown key"),
])
def test_bad_robot_yaml_names_the_line_and_key(tmp_path, transform, expected):
    path = bad_yaml(tmp_path, transform)
    with pytest.raises(InputError) as err:
        load_robot(str(path))
    assert f"{path}" in str(err.value) and expected in str(err.value), str(err.value)


def test_unknown_robot_lists_available():
    with pytest.raises(InputError, match="available: .*talos"):
        load_robot("hrp2")


def test_a_bad_robot_file_given_to_a_run_is_named_itself(tmp_path, capsys, demo_bvh):
    from dynamimic.cli import main

    path = bad_yaml(tmp_path, lambda t: t.replace("{body: Head,", "{bdy: Head,"))
    assert main(["run", "--mocap", str(demo_bvh), "--robot", str(path), "-o", str(tmp_path / "out")]) == 2
    assert f"{path}:" in capsys.readouterr().err and not (tmp_path / "out").exists()

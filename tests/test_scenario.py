"""Scenario files: validation with file, line and key; the README and examples/ run; the demo's edits
do what they say, measured on two real runs; the report and the retargeting cache."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml

from dynamimic.cli import main
from dynamimic.control.loop import Motion

from conftest import REPO, require_shared_data
from test_dynamics import check_physics

DEMO_SCENARIO = REPO / "src" / "dynamimic" / "scenario" / "demo.yaml"


def readme_scenario() -> str:
    """The complete example of the README's scenario section (the one ```yaml block)."""
    blocks = re.findall(r"```yaml\n(.*?)```", (REPO / "README.md").read_text(), flags=re.S)
    assert len(blocks) == 1, "the README should hold exactly one ```yaml scenario example"
    return blocks[0]


@pytest.fixture(scope="module")
def demo_folder(tmp_path_factory, demo_bvh):
    """A folder with the demo dance and room for scenarios that use it."""
    folder = tmp_path_factory.mktemp("scenarios")
    shutil.copy(demo_bvh, folder / "demo_dance.bvh")
    return folder


# ----- validation -----

def write(folder: Path, name: str, text: str) -> Path:
    path = folder / name
    path.write_text(text)
    return path


INVALID = [
    ("unknown key", "dynamics:\n  dt: 0.001\n  stifness: 3\n", 4, "dynamics.stifness", "unknown key"),
    ("frame", "edits:\n  - task: operational\n    name: e\n    frame: arm_right_9_link\n    axes: [z]\n"
              "    window: [1, 2]\n    priority: 80\n    offset: {kind: constant, value: [0.1]}\n",
     5, "edits[0].frame", "not a frame of talos"),
    ("joint", "edits:\n  - task: operational\n    name: e\n    frame: leg_right_4_link\n    axes: [x]\n"
              "    window: auto\n    oscillation_of: knee\n    priority: 80\n"
              "    offset: {kind: sinusoid, amplitude: [0.01], frequency: auto}\n",
     8, "edits[0].oscillation_of", "not a joint of talos"),
    ("window outside the clip", "edits:\n  - task: slide\n    name: s\n    foot: left_sole_link\n"
                                "    window: [8.0, 12.0]\n    priority: 20\n", 6, "edits[0].window", "inside the clip"),
    ("priority below the posture", "edits:\n  - task: operational\n    name: e\n    frame: arm_right_7_link\n"
                                   "    axes: [z]\n    window: [1, 2]\n    priority: 120\n"
                                   "    offset: {kind: constant, value: [0.1]}\n",
     8, "edits[0].priority", "must override"),
    ("values per axis", "edits:\n  - task: operational\n    name: e\n    frame: arm_right_7_link\n"
                        "    axes: [y, z]\n    window: [1, 2]\n    priority: 80\n"
                        "    offset: {kind: constant, value: [0.1]}\n", 9, "edits[0].offset.value", "one value per axis"),
    ("not a foot", "edits:\n  - task: slide\n    name: s\n    foot: arm_left_7_link\n    window: [1, 2]\n"
                   "    priority: 20\n", 5, "edits[0].foot", "not a sole"),
    ("bad type", "dynamics:\n  dt: fast\n", 3, "dynamics.dt", "valid number"),
    ("no runs", "dynamics:\n  max_runs: 0\n", 3, "dynamics.max_runs", "greater than 0"),
    ("control period of a second", "dynamics:\n  dt: 1\n", 3, "dynamics.dt", "less than or equal to 0.01"),
    ("infinite gain", "stack:\n  posture: {kp: .inf}\n", 3, "stack.posture.kp", "finite number"),
    ("negative priority", "edits:\n  - task: slide\n    name: s\n    foot: left_sole_link\n    window: [1, 2]\n"
                          "    priority: -5\n", 7, "edits[0].priority", "greater than or equal to 0"),
]


@pytest.mark.parametrize("case,body,line,key,message", INVALID, ids=[c[0] for c in INVALID])
def test_invalid_scenarios_name_file_line_and_key_and_write_nothing(demo_folder, tmp_path, capsys, case, body, line,
                                                                     key, message):
    path = write(demo_folder, f"bad_{case.replace(' ', '_')}.yaml", "mocap: demo_dance.bvh\n" + body)
    out = tmp_path / "out"
    assert main(["run", str(path), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"{path}:{line}: {key}:" in err, err
    assert message in err, err
    assert not out.exists()


BAD_OPTIONS = [
    (["--dt", "0"], "--dt: expected a number in (0, 0.01] s"),
    (["--dt", "nan"], "--dt: expected a number in (0, 0.01] s"),
    (["--dt", "1"], "--dt: expected a number in (0, 0.01] s"),
    (["--duration", "-1"], "--duration: expected a number in (0, 1e+09]"),
    (["--duration", "inf"], "--duration: expected a number in (0, 1e+09]"),
    (["--posture-kp", "-5"], "--posture-kp: expected a number"),
    (["--bvh-scale", "nan"], "--bvh-scale: expected a number"),
]


@pytest.mark.parametrize("options,message", BAD_OPTIONS, ids=[" ".join(o) for o, _ in BAD_OPTIONS])
def test_an_option_out_of_range_is_refused_before_any_work(demo_folder, tmp_path, capsys, options, message):
    out = tmp_path / "out"
    with pytest.raises(SystemExit) as stop:
        main(["run", "--mocap", str(demo_folder / "demo_dance.bvh"), "-o", str(out), *options])
    assert stop.value.code == 2 and message in capsys.readouterr().err
    assert not out.exists()


def test_a_duration_beyond_the_clip_and_an_unusable_output_folder_are_refused(demo_folder, tmp_path, capsys):
    clip = str(demo_folder / "demo_dance.bvh")
    assert main(["run", "--mocap", clip, "-o", str(tmp_path / "o"), "--duration", "100"]) == 2
    assert "--duration: 100 s is longer than the clip (9.99 s)" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()
    a_file = tmp_path / "a_file"
    a_file.write_text("")
    for out, message in (("", "an output folder is needed"), (str(a_file), "is a file"),
                         (str(a_file / "under"), "is a file, so no folder can be made under it")):
        assert main(["run", "--mocap", clip, "-o", out]) == 2
        assert message in capsys.readouterr().err
    assert a_file.read_text() == ""


YAML_REFUSED = [
    ("a key twice", "dynamics:\n  dt: 0.001\n  dt: 0.002\n", ":4: dt: given twice (first at line 3)"),
    ("an alias bomb", "a: &a [x, x, x, x, x, x, x, x, x]\nb: &b [*a, *a, *a, *a, *a, *a, *a, *a, *a]\n"
                      "c: [*b, *b, *b, *b, *b, *b, *b, *b, *b]\n", ":2: YAML anchors and aliases"),
    ("a Python tag", "dynamics: !!python/object/apply:os.system ['true']\n", "not valid YAML"),
]


@pytest.mark.parametrize("case,body,message", YAML_REFUSED, ids=[c[0] for c in YAML_REFUSED])
def test_yaml_that_could_mislead_or_explode_is_refused_with_its_line(demo_folder, tmp_path, capsys, case, body,
                                                                      message):
    path = write(demo_folder, f"refused_{case.replace(' ', '_')}.yaml", "mocap: demo_dance.bvh\n" + body)
    assert main(["run", str(path), "-o", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert f"{path}" in err and message in err, err
    assert not (tmp_path / "o").exists()


def test_missing_mocap_and_broken_yaml(demo_folder, tmp_path, capsys):
    path = write(demo_folder, "nomocap.yaml", "robot: talos\nmocap: nowhere.bvh\n")
    assert main(["run", str(path), "-o", str(tmp_path / "o")]) == 2
    assert f"{path}:2: mocap:" in capsys.readouterr().err
    path = write(demo_folder, "broken.yaml", "mocap: demo_dance.bvh\nedits: [\n")
    assert main(["run", str(path), "-o", str(tmp_path / "o")]) == 2
    assert "not valid YAML" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_the_run_limit_reaches_the_reshaping_from_the_file_and_the_command_line(demo_folder, tmp_path, monkeypatch):
    """dynamics.max_runs (a scenario file) and --max-runs (run --mocap) are the reshaping's max_runs."""
    from dynamimic.control.reshape import MAX_RUNS
    from dynamimic.scenario import run as scenario_run

    seen = []

    def stop_at_once(*args, max_runs, **kwargs):
        seen.append(max_runs)
        raise KeyboardInterrupt   # nothing to simulate for this check

    monkeypatch.setattr(scenario_run, "run_reshaped", stop_at_once)
    path = write(demo_folder, "runs.yaml", "mocap: demo_dance.bvh\ndynamics:\n  max_runs: 9\n")
    for argv in (["run", str(path)], ["run", "--mocap", str(demo_folder / "demo_dance.bvh"), "--max-runs", "3"],
                 ["run", "--mocap", str(demo_folder / "demo_dance.bvh")]):
        assert main(argv + ["-o", str(tmp_path / "o")]) == 130
    assert seen == [9, 3, MAX_RUNS] and not (tmp_path / "o").exists()


# ----- the documented scenarios run -----

def test_readme_scenario_loads_and_runs(demo_folder, tmp_path):
    text = readme_scenario()
    assert yaml.safe_load(text)["mocap"] == "demo_dance.bvh"
    path = write(demo_folder, "readme.yaml", text)
    out = tmp_path / "readme"
    assert main(["run", str(path), "-o", str(out), "--duration", "1.2"]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["dynamics"]["steps"] == 1201
    assert {"dynamics", "validation", "edits", "analysis", "retarget"} <= set(metrics)


@pytest.mark.parametrize("example", sorted((REPO / "examples").glob("*.yaml")), ids=lambda p: p.name)
def test_examples_load_and_run(example, tmp_path, demo_bvh):
    """Each example, copied with the repository's layout around it: the demo dance where the README's
    main command writes it (out/demo/), the shared clips next to the repository."""
    root = tmp_path / "repo"
    (root / "examples").mkdir(parents=True)
    (root / "out" / "demo").mkdir(parents=True)
    shutil.copy(demo_bvh, root / "out" / "demo" / "demo_dance.bvh")
    copy = root / "examples" / example.name
    shutil.copy(example, copy)
    if "shared" in yaml.safe_load(example.read_text())["mocap"]:
        require_shared_data()
        (tmp_path / "shared").symlink_to(REPO.parent / "shared")
    out = tmp_path / example.stem
    assert main(["run", str(copy), "-o", str(out), "--duration", "0.6"]) == 0
    assert (out / "report.html").is_file() and (out / "motion.npz").is_file()


def test_demo_scenario_is_the_readme_example():
    """One way to do each thing: the README documents the scenario that `dynamimic demo` runs."""
    assert yaml.safe_load(readme_scenario()) == yaml.safe_load(DEMO_SCENARIO.read_text())


# ----- the demo: the paper's three edits, measured on real runs -----

@pytest.fixture(scope="module")
def demo_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo")
    assert main(["demo", "-o", str(out)]) == 0
    return out, json.loads((out / "metrics.json").read_text())


def _edit(metrics, prefix):
    return [e for e in metrics["edits"] if e["name"].startswith(prefix)]


def test_demo_knee_edit_enhances_the_bounce_at_the_found_frequency(demo_run):
    _, metrics = demo_run
    knees = _edit(metrics, "knee bounce")
    assert len(knees) == 2
    for edit in knees:
        assert all(f == pytest.approx(2.7, rel=0.05) for f in edit["frequency_hz"])   # found, not given
        for window in edit["effect"]:
            assert window["edited_amplitude"] > window["baseline_amplitude"] + 0.4 * window["requested"]
            assert window["edited_joint_amplitude_rad"] > window["baseline_joint_amplitude_rad"]


def test_demo_hand_edit_raises_the_peaks_by_about_the_offset(demo_run):
    out, metrics = demo_run
    (hand,) = _edit(metrics, "raise right hand")
    (z,) = hand["effect"]
    assert z["edited_peak_mean"] - z["reference_peak_mean"] == pytest.approx(0.10, abs=0.03)
    assert z["edited_peak_mean"] > z["baseline_peak_mean"] + 0.07
    assert metrics["dynamics"]["max_dynamics_residual"] < 1e-6
    check_physics(Motion.load(out / "motion.npz"), _talos(), stride=97)


def test_demo_slide_moves_the_left_foot_in_the_floor_plane_with_the_zmp_in_the_right_foot(demo_run):
    _, metrics = demo_run
    (slide,) = _edit(metrics, "slide left foot")
    effect = slide["effect"]
    assert np.allclose(effect["displacement_m"][:2], slide["displacement"], atol=3e-3)
    assert effect["max_height_change_m"] < 1e-3 and effect["max_tilt_rad"] < 5e-3
    assert effect["min_zmp_margin_in_support_foot_m"] > -1e-6
    # the window was found where the posture-only ZMP lies in the right foot alone
    start, end = slide["windows"][0]
    assert any(i["foot"] == "right_sole_link" and i["start"] <= start and end <= i["end"]
               for i in metrics["analysis"]["single_foot_zmp"])


def test_demo_passes_the_mujoco_check(demo_run):
    _, metrics = demo_run
    reshaped = metrics["validation"]["reshaped"]
    assert not reshaped["fell"]
    assert reshaped["max_foot_slip_m"] < 0.01
    assert reshaped["max_torque_ratio"] <= 1.0
    assert metrics["dynamics"]["hqp_failures"] == 0


def test_demo_report_is_self_contained(demo_run):
    out, _ = demo_run
    page = (out / "report.html").read_text()
    assert page.count("data:image/png;base64,") >= 7
    assert "http://" not in page and "https://" not in page
    assert not re.search(r"src=['\"](?!data:)", page)
    for name in ("timeline", "scalogram", "edit_0", "zmp", "validation", "fidelity"):
        assert (out / "plots" / f"{name}.png").stat().st_size > 10_000
    assert not (out / "plots" / "footsteps.png").exists()   # (a run that plans has them)


def test_a_planned_run_reports_its_plan_and_footsteps(demo_folder, tmp_path):
    out = tmp_path / "planned"
    assert main(["run", "--mocap", str(demo_folder / "demo_dance.bvh"), "--plan", "--duration", "1.2",
                 "-o", str(out)]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    plan = metrics["plan"]
    assert plan["solver"] == "crocoddyl BoxFDDP" and plan["knots"] == 121
    assert {"body", "orientation", "posture", "cone", "limits", "torque"} <= set(plan["costs"])
    assert plan["violations"]["shooting_defect"]["max"] < 1e-6
    assert metrics["fidelity"]["world"]["mean_m"] < 0.05
    for name in ("fidelity", "footsteps"):
        assert (out / "plots" / f"{name}.png").stat().st_size > 10_000
    assert "Footsteps: the plan" in (out / "report.html").read_text()


def test_editing_and_running_again_reuses_the_retargeting(demo_run, tmp_path, capsys):
    out, _ = demo_run
    scenario = out / "scenario.yaml"
    edited = yaml.safe_load(scenario.read_text())
    edited["edits"] = edited["edits"][2:3]   # keep the hand edit only
    path = write(out, "edited.yaml", yaml.safe_dump(edited))
    assert main(["run", str(path), "-o", str(tmp_path / "again"), "--duration", "0.3"]) == 0
    assert "retargeting from the cache" in capsys.readouterr().out
    assert json.loads((tmp_path / "again" / "retarget.json").read_text())["frames"] == 2000


def test_analyze_command_on_the_demo(demo_run, capsys):
    out, _ = demo_run
    assert main(["analyze", str(out), "--joint", "leg_right_4_joint"]) == 0
    text = capsys.readouterr().out
    assert re.search(r"leg_right_4_joint: oscillates in \[0\.\d\d, 3\.\d\d\] s, salient scale a = 3\d", text)
    result = json.loads((out / "analysis.json").read_text())
    assert result["single_foot_zmp"] and (out / "plots" / "scalogram_leg_right_4_joint.png").is_file()


def _talos():
    from dynamimic.robot import load_robot

    return load_robot("talos")


# ----- a run's folder: whole or untouched -----

def test_a_run_replaces_an_earlier_runs_outputs_and_leaves_nothing_beside(demo_folder, tmp_path):
    out = tmp_path / "out"
    (out / "baseline").mkdir(parents=True)
    (out / "baseline" / "motion.npz").write_text("an earlier run with edits")
    (out / "plots").mkdir()
    (out / "plots" / "old.png").write_text("")
    (out / "notes.txt").write_text("the user's own")
    assert main(["run", "--mocap", str(demo_folder / "demo_dance.bvh"), "-o", str(out), "--duration", "0.3"]) == 0
    assert not (out / "baseline").exists() and not (out / "plots" / "old.png").exists()
    assert (out / "metrics.json").is_file() and (out / "notes.txt").read_text() == "the user's own"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]   # no staging folder, no lock left


def test_a_second_run_into_a_folder_being_written_is_refused(demo_folder, tmp_path, capsys):
    import fcntl

    out = tmp_path / "out"
    with open(tmp_path / ".out.lock", "a") as lock:   # (what a run in progress holds)
        fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        assert main(["run", "--mocap", str(demo_folder / "demo_dance.bvh"), "-o", str(out)]) == 2
    assert "another dynamimic run is writing there now" in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.parametrize("cut,status,message", [(KeyboardInterrupt, 130, "interrupted"),
                                                (RuntimeError("boom"), 1, "internal error (RuntimeError: boom)")])
def test_a_run_cut_short_says_so_in_one_line_and_leaves_the_folder_as_it_was(demo_folder, tmp_path, capsys,
                                                                            monkeypatch, cut, status, message):
    import dynamimic.scenario.run as run

    def cut_short(*args, **kwargs):
        raise cut

    monkeypatch.setattr(run, "measure", cut_short)
    out = tmp_path / "deeper" / "out"
    assert main(["run", "--mocap", str(demo_folder / "demo_dance.bvh"), "-o", str(out), "--duration", "0.2"]) == status
    err = capsys.readouterr().err
    last = err.splitlines()[-1]   # (after the progress line of the loop)
    assert message in last and last.startswith("dynamimic: ") and "Traceback" not in err
    assert not (tmp_path / "deeper").exists()   # (the folders the run made for itself are gone too)
    if status == 1:
        log = Path(last.split("report it with ")[1].split(",")[0])
        assert "RuntimeError: boom" in log.read_text()


def test_ctrl_c_in_a_real_run_ends_with_one_line_and_status_130(demo_folder, tmp_path):
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "out"
    child = subprocess.Popen([sys.executable, "-m", "dynamimic.cli", "run", "--mocap", str(demo_folder / "demo_dance.bvh"),
                              "-o", str(out)], stderr=subprocess.PIPE, text=True,
                             # (as from a terminal: a shell's background job, CI's maybe, ignores SIGINT)
                             preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    staging = tmp_path / ".out.partial"   # (made as the run starts: its retargeting and loop follow)
    deadline = time.monotonic() + 60.0
    while not staging.exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(0.5)   # (into the retargeting or the loop: a few seconds of work are left)
    child.send_signal(signal.SIGINT)
    _, err = child.communicate(timeout=60)
    assert child.returncode == 130, err
    assert err.splitlines()[-1].startswith("dynamimic: interrupted") and "Traceback" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == []

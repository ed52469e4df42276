"""The scenario file: one YAML document that describes a whole run (docs/reference.md lists its keys).

Validation happens in two passes, both before any computation, and every error names the file, the
line and the key:

1. the shape (pydantic models, unknown keys refused): types, ranges, required keys;
2. the meaning, against the robot and the clip: frames, joints and feet the robot has, windows inside
   the clip, offsets with one value per axis, and priorities that rank each edit above the posture of
   the joints it moves (smaller numbers are solved first).
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal, Union

from pydantic import BaseModel, ConfigDict, Field, PositiveInt, ValidationError, model_validator

from ..control.edits import AXES
from ..control.reshape import MAX_RUNS
from ..errors import InputError
from ..yamlfile import dotted, key_lines, line_of, parse_yaml

Axis = Literal["x", "y", "z", "roll", "pitch", "yaw"]
Positive = Annotated[float, Field(gt=0.0, allow_inf_nan=False)]
Priority = Annotated[float, Field(ge=0.0, allow_inf_nan=False)]   # smaller numbers are solved first
ControlPeriod = Annotated[float, Field(gt=0.0, le=0.01, allow_inf_nan=False)]   # s: 100 Hz at the slowest
WindowSpec = Union[tuple[float, float], Literal["auto"]]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class RetargetSpec(_Strict):
    bvh_scale: Positive | None = None


class DynamicsSpec(_Strict):
    dt: ControlPeriod = 0.001
    duration: Positive | None = None
    friction: bool = True
    torque_limits: bool = True
    joint_limits: bool = True
    feedforward: bool = False
    max_runs: PositiveInt = MAX_RUNS   # reshaping: runs at most, each from t = 0
    plan: bool = False                 # the look-ahead (dynamimic.plan) before the 1 kHz stack


class GroupSpec(_Strict):
    priority: float | None = None
    kp: Positive | None = None


class PostureSpec(_Strict):
    priority: float = 100.0
    kp: Positive = 100.0
    groups: dict[str, GroupSpec] = {}


class BalanceSpec(_Strict):
    priority: float = 60.0           # the COM's x-y over the soles
    height_priority: float = 62.0    # its height
    kp: Positive = 100.0


class SwingSpec(_Strict):
    priority: float = 61.0              # a swinging sole's position
    orientation_priority: float = 65.0  # its orientation
    kp: Positive = 400.0


class StackSpec(_Strict):
    posture: PostureSpec = PostureSpec()
    balance: BalanceSpec | None = BalanceSpec()
    swing_feet: SwingSpec = SwingSpec()


class ConstantOffset(_Strict):
    kind: Literal["constant"]
    value: list[float]


class SinusoidOffset(_Strict):
    kind: Literal["sinusoid"]
    amplitude: list[float]
    frequency: Positive | Literal["auto"]
    phase: float | Literal["auto"] = "auto"


class KeyframesOffset(_Strict):
    kind: Literal["keyframes"]
    times: list[float] = Field(min_length=1)
    values: list[list[float]] = Field(min_length=1)

    @model_validator(mode="after")
    def _one_value_per_time(self):
        if len(self.times) != len(self.values):
            raise ValueError(f"{len(self.times)} times but {len(self.values)} values")
        if any(b <= a for a, b in zip(self.times, self.times[1:])):
            raise ValueError("times must increase")
        return self


Offset = Annotated[Union[ConstantOffset, SinusoidOffset, KeyframesOffset], Field(discriminator="kind")]


class OperationalEdit(_Strict):
    task: Literal["operational"]
    name: str
    frame: str
    axes: list[Axis] = Field(min_length=1)
    window: WindowSpec
    priority: Priority
    offset: Offset
    kp: Positive = 100.0
    ramp: float = Field(0.3, ge=0.0)
    oscillation_of: str | None = None   # joint whose oscillation windows/frequency/phase `auto` follows


class SlideEdit(_Strict):
    task: Literal["slide"]
    name: str
    foot: str
    window: WindowSpec
    priority: Priority
    displacement: tuple[float, float] = (0.0, 0.0)
    kp: Positive = 400.0


Edit = Annotated[Union[OperationalEdit, SlideEdit], Field(discriminator="task")]


class Scenario(_Strict):
    mocap: str
    robot: str = "talos"
    retarget: RetargetSpec = RetargetSpec()
    dynamics: DynamicsSpec = DynamicsSpec()
    stack: StackSpec = StackSpec()
    edits: list[Edit] = []


# ----- reading, with line numbers -----

class LoadedScenario:
    """A validated scenario, its file, and the line of every key (for later errors)."""

    def __init__(self, spec: Scenario, path: Path, lines: dict[tuple, int]):
        self.spec = spec
        self.path = path
        self._lines = lines

    @property
    def mocap_path(self) -> Path:
        p = Path(self.spec.mocap)
        return p if p.is_absolute() else self.path.parent / p

    def error(self, loc: tuple, problem: str) -> InputError:
        return InputError(f"{self.path}:{line_of(self._lines, loc)}: {dotted(loc)}", problem)


def read_scenario(path: Path) -> LoadedScenario:
    """Parse and check the shape of a scenario file (pass 1)."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as e:
        raise InputError(str(path), f"cannot read the scenario: {e.strerror}") from None
    data, node = parse_yaml(text, str(path))
    if not isinstance(data, dict):
        raise InputError(f"{path}:1", "expected a mapping of keys (mocap, robot, dynamics, stack, edits)")
    lines = key_lines(node)
    try:
        spec = Scenario.model_validate(data)
    except ValidationError as e:
        first = e.errors()[0]
        loc = tuple(p for p in first["loc"] if not _is_union_label(p))
        raise InputError(f"{path}:{line_of(lines, loc)}: {dotted(loc) or '(top level)'}", _describe(first)) from None
    return LoadedScenario(spec, path, lines)


_DISCRIMINATORS = {"operational", "slide", "constant", "sinusoid", "keyframes"}


def _is_union_label(part) -> bool:
    """pydantic puts the union member it tried into an error's location ('slide', "literal['auto']",
    'tuple[float, float]'): not a key of the file."""
    return isinstance(part, str) and (part in _DISCRIMINATORS or "[" in part or "'" in part)


def _describe(error: dict) -> str:
    kind, msg = error["type"], error["msg"]
    if kind == "extra_forbidden":
        return "unknown key"
    if kind == "missing":
        return "missing key"
    if kind == "union_tag_invalid":
        return f"{msg}"
    return f"{msg} (got {error.get('input')!r})"


# ----- pass 2: the meaning, against the robot and the clip -----

def check_scenario(loaded: LoadedScenario, robot, clip_duration: float) -> None:
    """Frames, joints, feet, windows and priorities (pass 2); raises the first InputError found."""
    spec = loaded.spec
    for group in spec.stack.posture.groups:
        if group not in robot.joint_groups:
            raise loaded.error(("stack", "posture", "groups", group),
                               f"robot {robot.name} has no joint group {group!r} ({', '.join(robot.joint_groups)})")
    if spec.dynamics.duration is not None and spec.dynamics.duration > clip_duration + 1e-9:
        raise loaded.error(("dynamics", "duration"), f"{spec.dynamics.duration} s is longer than the clip "
                           f"({clip_duration:.2f} s)")
    names = set()
    for i, edit in enumerate(spec.edits):
        at = ("edits", i)
        if edit.name in names:
            raise loaded.error(at + ("name",), f"a second edit named {edit.name!r}; names must be unique")
        names.add(edit.name)
        _check_window(loaded, at, edit.window, clip_duration)
        if isinstance(edit, OperationalEdit):
            _check_operational(loaded, at, edit, robot, spec.dynamics.dt)
            frame = edit.frame
            lowest = edit.priority
        else:
            if edit.foot not in [c.frame for c in robot.contacts]:
                raise loaded.error(at + ("foot",), f"{edit.foot!r} is not a sole of {robot.name} "
                                   f"({', '.join(c.frame for c in robot.contacts)})")
            frame, lowest = edit.foot, edit.priority + 1   # the x-y move sits one level below the hold
        _check_priority(loaded, at, frame, lowest, robot)


def _check_window(loaded, at, window, clip_duration) -> None:
    if window == "auto":
        return
    start, end = window
    if not (0.0 <= start < end <= clip_duration + 1e-9):
        raise loaded.error(at + ("window",), f"[{start}, {end}] is not a window inside the clip "
                           f"[0, {clip_duration:.2f}] s (start < end expected)")


def _check_operational(loaded, at, edit: OperationalEdit, robot, dt: float) -> None:
    if not robot.model.existFrame(edit.frame):
        raise loaded.error(at + ("frame",), f"{edit.frame!r} is not a frame of {robot.name}")
    if edit.oscillation_of is not None and edit.oscillation_of not in robot.actuated_joint_names:
        raise loaded.error(at + ("oscillation_of",), f"{edit.oscillation_of!r} is not a joint of {robot.name}")
    offset = edit.offset
    auto = edit.window == "auto" or (isinstance(offset, SinusoidOffset) and "auto" in (offset.frequency, offset.phase))
    if auto and edit.oscillation_of is None:
        raise loaded.error(at + ("oscillation_of",), "an `auto` window, frequency or phase needs the joint whose "
                           "oscillation it follows (oscillation_of: JOINT)")
    if edit.window == "auto" and not isinstance(offset, SinusoidOffset):
        raise loaded.error(at + ("window",), "`auto` windows are the oscillation windows of a joint: only for "
                           "sinusoid offsets")
    values = {"constant": "value", "sinusoid": "amplitude", "keyframes": "values"}[offset.kind]
    rows = offset.values if isinstance(offset, KeyframesOffset) else [getattr(offset, values)]
    for row in rows:
        if len(row) != len(edit.axes):
            raise loaded.error(at + ("offset", values), f"{len(row)} values for {len(edit.axes)} axes "
                               f"({', '.join(edit.axes)}): one value per axis expected")


def _check_priority(loaded, at, frame: str, lowest: float, robot) -> None:
    """The edit (its lowest level) must rank above the posture of every group with a joint that moves
    the frame: otherwise the posture, solved first, leaves it nothing."""
    model = robot.model
    parent = model.frames[model.getFrameId(frame)].parentJoint
    moving = {model.names[j] for j in model.supports[parent]}
    posture = loaded.spec.stack.posture
    for group, joints in robot.joint_groups.items():
        if not moving.intersection(joints):
            continue
        override = posture.groups.get(group)
        priority = override.priority if override and override.priority is not None else posture.priority
        if lowest >= priority:
            raise loaded.error(at + ("priority",), f"{lowest:g} ranks the edit at or below the posture of "
                               f"{group} (priority {priority:g}), which it must override: smaller numbers are "
                               f"solved first, use less than {priority:g}")


__all__ = ["AXES", "LoadedScenario", "Scenario", "check_scenario", "read_scenario"]

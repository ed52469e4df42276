"""`RobotModel`: a thin layer over a Pinocchio model, built from one YAML file (robots/<name>.yaml).

Everything robot-specific (URDF, SRDF posture, soles and their contact vertices, joint groups, the
map from human bodies to robot frames) lives in the YAML; adding a robot means adding a file.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
import pinocchio as pin

from ..errors import InputError
from ..yamlfile import dotted, key_lines, line_of, parse_yaml

ROBOTS_DIR = Path(__file__).parent / "robots"
ERD_PREFIX = "example-robot-data/"


def example_robot_data_dir() -> Path:
    """The robots folder that the example-robot-data wheel installs (it has no Python module)."""
    for entry in map(Path, [sys.prefix, *sys.path]):
        for base in (entry, entry / "lib" / f"python{sys.version_info.major}.{sys.version_info.minor}" / "site-packages"):
            candidate = base / "cmeel.prefix" / "share" / "example-robot-data" / "robots"
            if candidate.is_dir():
                return candidate
    raise InputError("example-robot-data", "package not found: install it with `pip install example-robot-data`")


@dataclass(frozen=True)
class ContactSurface:
    """A rigid planar contact (paper §II-B): a sole frame and its vertices (np x 3, sole frame)."""

    frame: str
    frame_id: int
    vertices: np.ndarray


@dataclass(frozen=True)
class MocapLink:
    """One term of eq. (28): a human body tracked by a robot frame."""

    body: str
    frame: str
    frame_id: int
    w_position: float
    w_orientation: float
    parent: str | None
    contact: str | None


@dataclass
class RobotModel:
    name: str
    model: pin.Model
    q_reference: np.ndarray
    q_calibration: np.ndarray
    contacts: list[ContactSurface]
    friction: float
    joint_groups: dict[str, list[str]]
    mocap_map: list[MocapLink]
    source: str
    urdf_path: Path

    # ----- joints -----
    @property
    def nq(self) -> int:
        return self.model.nq

    @property
    def nv(self) -> int:
        return self.model.nv

    @property
    def actuated_joint_names(self) -> list[str]:
        """Joint names in the order of q[7:] and v[6:] (all non-root joints are 1-dof here)."""
        return list(self.model.names[2:])

    def joint_v_index(self, joint: str) -> int:
        return self.model.idx_vs[self._joint_id(joint)]

    def joint_q_index(self, joint: str) -> int:
        return self.model.idx_qs[self._joint_id(joint)]

    def group_v_indices(self, group: str) -> np.ndarray:
        if group not in self.joint_groups:
            raise KeyError(f"robot {self.name}: no joint group {group!r} (groups: {', '.join(self.joint_groups)})")
        return np.array([self.joint_v_index(j) for j in self.joint_groups[group]], dtype=int)

    def _joint_id(self, joint: str) -> int:
        if not self.model.existJointName(joint):
            raise KeyError(f"robot {self.name}: no joint {joint!r}")
        return self.model.getJointId(joint)

    @property
    def q_lower(self) -> np.ndarray:
        return self.model.lowerPositionLimit

    @property
    def q_upper(self) -> np.ndarray:
        return self.model.upperPositionLimit

    def frame_id(self, frame: str) -> int:
        if not self.model.existFrame(frame):
            raise KeyError(f"robot {self.name}: no frame {frame!r}")
        return self.model.getFrameId(frame)

    @property
    def mocap_root(self) -> MocapLink:
        """The mocap map's root link (the one with no parent: the hips on the base)."""
        return next(link for link in self.mocap_map if link.parent is None)

    def contact(self, frame: str) -> ContactSurface:
        for c in self.contacts:
            if c.frame == frame:
                return c
        raise KeyError(f"robot {self.name}: no contact surface on {frame!r}")


def available_robots() -> list[str]:
    return sorted(p.stem for p in ROBOTS_DIR.glob("*.yaml"))


def _resolve(path_text: str, yaml_path: Path) -> Path:
    if path_text.startswith(ERD_PREFIX):
        return example_robot_data_dir() / path_text[len(ERD_PREFIX):]
    p = Path(path_text)
    return p if p.is_absolute() else yaml_path.parent / p


KNOWN_KEYS = {
    (): {"name", "urdf", "srdf", "reference_posture", "calibration_posture", "contacts", "joint_groups", "mocap_map"},
    ("contacts",): {"friction", "soles"},
    ("contacts", "soles", 0): {"frame", "vertices"},
    ("mocap_map", 0): {"body", "frame", "position", "orientation", "parent", "contact"},
}


class _RobotFile:
    """A robot YAML's values and where each key is: errors name `file:line: key`."""

    def __init__(self, path: Path, text: str):
        self.path = path
        self.spec, node = parse_yaml(text, str(path))
        if not isinstance(self.spec, dict):
            raise InputError(f"{path}:1", "expected a mapping of keys at the top level")
        self.lines = key_lines(node)
        self._refuse_unknown(self.spec, ())

    def error(self, loc: tuple, problem: str) -> InputError:
        return InputError(f"{self.path}:{line_of(self.lines, loc)}: {dotted(loc) or '(top level)'}", problem)

    def require(self, mapping: dict, loc: tuple, key: str, kind=None):
        if not isinstance(mapping, dict) or key not in mapping:
            raise self.error(loc, f"missing key {key!r}")
        value = mapping[key]
        if kind is not None and not isinstance(value, kind):
            raise self.error(loc + (key,), f"expected a {kind.__name__}, got {type(value).__name__}")
        return value

    def _refuse_unknown(self, value, loc: tuple) -> None:
        """Every mapping at a KNOWN_KEYS place (list items as item 0) holds only its keys."""
        shape = tuple(0 if isinstance(part, int) else part for part in loc)
        if isinstance(value, dict):
            known = KNOWN_KEYS.get(shape)
            for key, item in value.items():
                if known is not None and key not in known:
                    raise self.error(loc + (key,), f"unknown key; expected one of {', '.join(sorted(known))}")
                self._refuse_unknown(item, loc + (key,))
        elif isinstance(value, list):
            for i, item in enumerate(value):
                self._refuse_unknown(item, loc + (i,))


@lru_cache(maxsize=8)
def load_robot(name_or_path: str) -> RobotModel:
    """Load `robots/<name>.yaml` (or a YAML file path) into a `RobotModel`."""
    path = Path(name_or_path)
    if path.suffix not in (".yaml", ".yml"):
        path = ROBOTS_DIR / f"{name_or_path}.yaml"
        if not path.is_file():
            raise InputError("--robot", f"unknown robot {name_or_path!r}; available: {', '.join(available_robots())}")
    where = str(path)
    try:
        text = path.read_text()
    except OSError as e:
        raise InputError(where, f"cannot read robot YAML: {e.strerror}") from None
    f = _RobotFile(path, text)
    spec = f.spec
    urdf = _resolve(f.require(spec, (), "urdf", str), path)
    srdf = _resolve(f.require(spec, (), "srdf", str), path)
    for label, p in (("urdf", urdf), ("srdf", srdf)):
        if not p.is_file():
            raise f.error((label,), f"file not found: {p}")
    model = pin.buildModelFromUrdf(str(urdf), pin.JointModelFreeFlyer())
    for j in range(2, model.njoints):
        if model.nqs[j] != 1 or model.nvs[j] != 1:
            raise f.error(("urdf",), f"joint {model.names[j]} has {model.nqs[j]} coordinates; "
                          "only 1-dof joints below the free flyer are supported")
    pin.loadReferenceConfigurations(model, str(srdf), False)
    posture = f.require(spec, (), "reference_posture", str)
    if posture not in model.referenceConfigurations:
        raise f.error(("reference_posture",), f"{posture!r} is not a group_state of {srdf.name}")
    q_ref = np.array(model.referenceConfigurations[posture])

    def joint_list(joints, loc):
        for i, j in enumerate(joints):
            if not isinstance(j, str) or not model.existJointName(j) or j == "root_joint":
                raise f.error(loc + (i,) if len(joints) > 1 else loc, f"{j!r} is not a joint of {urdf.name}")
        return list(joints)

    q_cal = q_ref.copy()
    for joint, value in (spec.get("calibration_posture") or {}).items():
        joint_list([joint], ("calibration_posture", joint))
        q_cal[model.idx_qs[model.getJointId(joint)]] = float(value)
    groups = {g: joint_list(js, ("joint_groups", g)) for g, js in f.require(spec, (), "joint_groups", dict).items()}

    def frame_id(frame, loc):
        if not isinstance(frame, str) or not model.existFrame(frame):
            raise f.error(loc, f"{frame!r} is not a frame of {urdf.name}")
        return model.getFrameId(frame)

    contacts_spec = f.require(spec, (), "contacts", dict)
    contacts = []
    for k, sole in enumerate(f.require(contacts_spec, ("contacts",), "soles", list)):
        loc = ("contacts", "soles", k)
        verts = np.array(f.require(sole, loc, "vertices"), dtype=float)
        if verts.ndim != 2 or verts.shape[1] != 3 or verts.shape[0] < 3:
            raise f.error(loc + ("vertices",), "expected at least 3 vertices of 3 coordinates")
        frame = f.require(sole, loc, "frame", str)
        contacts.append(ContactSurface(frame, frame_id(frame, loc + ("frame",)), verts))
    friction = float(contacts_spec.get("friction", 0.6))
    links = []
    for k, item in enumerate(f.require(spec, (), "mocap_map", list)):
        loc = ("mocap_map", k)
        body = f.require(item, loc, "body", str)
        frame = f.require(item, loc, "frame", str)
        links.append(MocapLink(body, frame, frame_id(frame, loc + ("frame",)),
                               float(item.get("position", 0.0)), float(item.get("orientation", 0.0)),
                               item.get("parent"), item.get("contact")))
    bodies = {link.body for link in links}
    for k, link in enumerate(links):
        if link.parent is not None and link.parent not in bodies:
            raise f.error(("mocap_map", k, "parent"), f"{link.parent!r} is not a mapped body")
        if link.contact is not None and link.contact not in {c.frame for c in contacts}:
            raise f.error(("mocap_map", k, "contact"), f"{link.contact!r} is not a sole frame")
    return RobotModel(spec.get("name", path.stem), model, q_ref, q_cal, contacts, friction, groups, links, where, urdf)

"""`dynamimic video`: an MP4 of a motion, rendered off-screen by MuJoCo (set MUJOCO_GL=egl or osmesa).

The robot plays the motion's configurations; beside it (1.2 m to its left) a stick figure of the
retargeted capture q*(t) — the mapped frames of the robot YAML joined to their parents — shows what the
dancer did, so the reshaping is seen at a glance.
"""

from __future__ import annotations

import os
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin

from ..errors import InputError
from ..robot.model import RobotModel
from .mujoco_model import build_simulation

STICK_OFFSET = np.array([0.0, 1.2, 0.0])
STICK_RADIUS = 0.015


class RenderingUnavailable(RuntimeError):
    """No OpenGL context could be made (no EGL/OSMesa): the message says what to install or set."""


def _renderer(model: mujoco.MjModel, height: int, width: int) -> mujoco.Renderer:
    try:
        return mujoco.Renderer(model, height, width)
    except Exception as e:  # MuJoCo raises plain Exceptions/RuntimeErrors from its GL back ends
        backend = os.environ.get("MUJOCO_GL", "(unset: GLFW, needs a display)")
        raise RenderingUnavailable(f"MuJoCo could not open an OpenGL context with MUJOCO_GL={backend}: {e}. "
                                   "Use MUJOCO_GL=egl (GPU or Mesa EGL) or MUJOCO_GL=osmesa (libosmesa6)") from None


def _stick_segments(robot: RobotModel, q_star: np.ndarray, data: pin.Data) -> list[tuple[np.ndarray, np.ndarray]]:
    pin.framesForwardKinematics(robot.model, data, q_star)
    by_body = {link.body: link for link in robot.mocap_map}
    segments = []
    for link in robot.mocap_map:
        if link.parent is not None:
            a = data.oMf[by_body[link.parent].frame_id].translation
            b = data.oMf[link.frame_id].translation
            segments.append((a + STICK_OFFSET, b + STICK_OFFSET))
    return segments


def render_video(robot: RobotModel, motion, path: Path, reference=None, fps: int = 30,
                 size: tuple[int, int] = (480, 640)) -> Path:
    """Write `path` (MP4, H.264) atomically; `reference` (a ReferenceTrajectory) adds the stick figure."""
    import imageio_ffmpeg

    sim = build_simulation(robot, float(motion.t[1] - motion.t[0]))
    model, data = sim.model, mujoco.MjData(sim.model)
    renderer = _renderer(model, *size)
    camera = mujoco.MjvCamera()
    camera.distance, camera.elevation, camera.azimuth = 3.5, -10.0, 160.0
    pin_data = robot.model.createData()
    times = np.arange(motion.t[0], motion.t[-1], 1.0 / fps)
    tmp = path.with_name(path.name + ".partial.mp4")
    writer = imageio_ffmpeg.write_frames(str(tmp), (size[1], size[0]), fps=fps, quality=7, macro_block_size=16)
    writer.send(None)
    try:
        for t in times:
            k = int(np.searchsorted(motion.t, t))
            data.qpos[:], data.qvel[:] = sim.to_mujoco(motion.q[k], motion.v[k])
            mujoco.mj_forward(model, data)
            camera.lookat[:] = data.xpos[sim.base_body] + STICK_OFFSET / 2 - [0, 0, 0.3]
            renderer.update_scene(data, camera)
            if reference is not None:
                _draw_sticks(renderer.scene, _stick_segments(robot, reference.configuration(float(t)), pin_data))
            writer.send(renderer.render())
        writer.close()
    except BaseException:
        writer.close()
        tmp.unlink(missing_ok=True)
        raise
    finally:
        renderer.close()
    os.replace(tmp, path)
    return path


def _draw_sticks(scene: mujoco.MjvScene, segments) -> None:
    for a, b in segments:
        if scene.ngeom >= scene.maxgeom:
            return
        geom = scene.geoms[scene.ngeom]
        mujoco.mjv_initGeom(geom, mujoco.mjtGeom.mjGEOM_CAPSULE, np.zeros(3), np.zeros(3), np.eye(3).ravel(),
                            np.array([0.2, 0.6, 1.0, 1.0], dtype=np.float32))
        mujoco.mjv_connector(geom, mujoco.mjtGeom.mjGEOM_CAPSULE, STICK_RADIUS, a, b)
        scene.ngeom += 1


def check_output(path: Path) -> Path:
    if path.suffix.lower() != ".mp4":
        raise InputError(str(path), "expected an output file name ending in .mp4")
    path.parent.mkdir(parents=True, exist_ok=True)
    return path

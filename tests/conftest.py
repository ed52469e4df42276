"""Shared fixtures: the real CMU clips (../shared from the repo root) and the demo dance."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

import dynamimic.physics  # noqa: F401  (chooses MuJoCo's off-screen GL back end before mujoco is imported)

REPO = Path(__file__).resolve().parents[1]
# The retargeting cache of the test session lives in the session's temporary folder, never in ~/.cache.
os.environ.setdefault("DYNAMIMIC_CACHE", str(Path(os.environ.get("TMPDIR", "/tmp")) / f"dynamimic-test-cache-{os.getpid()}"))
MOCAP_DIR = REPO.parent / "shared" / "data" / "mocap"
CMU_CLIPS = sorted(p.name for p in MOCAP_DIR.glob("*.bvh")) if MOCAP_DIR.is_dir() else []


def qhull_margin(point_xy, vertices_xy) -> float:
    """Distance from a point to the edge of the convex hull of the vertices by Qhull (positive inside,
    negative outside): the independent reference for the metrics' vectorised support_margins."""
    import numpy as np
    from scipy.spatial import ConvexHull

    equations = ConvexHull(vertices_xy).equations   # n·x + c <= 0 inside, n unit
    return float(-np.max(equations[:, :2] @ point_xy + equations[:, 2]))


def require_shared_data() -> Path:
    """The shared mocap folder; skip where absent, but fail under CI (the variable CI is set)."""
    if not CMU_CLIPS:
        if os.environ.get("CI"):
            pytest.fail(f"shared mocap clips not found at {MOCAP_DIR} (required when CI is set)")
        pytest.skip(f"shared mocap clips not found at {MOCAP_DIR}")
    return MOCAP_DIR


@pytest.fixture(scope="session")
def talos():
    from dynamimic.robot import load_robot

    return load_robot("talos")


@pytest.fixture(scope="session")
def demo_bvh(tmp_path_factory):
    from dynamimic.mocap.demo import write_demo_dance

    return write_demo_dance(tmp_path_factory.mktemp("demo") / "demo_dance.bvh")

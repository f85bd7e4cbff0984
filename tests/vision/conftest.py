"""Shared helpers for the vision tests: rendered scenes with known geometry."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

from smatui.vision.calibration import CameraIntrinsics
from smatui.vision.cameras import _texture_to_plane, rotation_xyz, warp_patch

REPO = Path(__file__).resolve().parents[2]


def render_checkerboard(
    K: CameraIntrinsics,
    R: np.ndarray,
    t_mm: np.ndarray,
    *,
    cols: int = 9,
    rows: int = 6,
    square_mm: float = 20.0,
    seed: int = 0,
) -> np.ndarray:
    """A checkerboard with (cols x rows) inner corners, board origin at t_mm, axes R, seen by K."""
    px_per_sq = 24
    sq = np.indices((rows + 1, cols + 1)).sum(axis=0) % 2
    tex = np.kron(sq, np.ones((px_per_sq, px_per_sq))) * 200.0 + 30.0
    margin = px_per_sq
    tex = np.pad(tex, margin, constant_values=230.0).astype(np.float32)
    w_mm = tex.shape[1] / px_per_sq * square_mm
    h_mm = tex.shape[0] / px_per_sq * square_mm
    # texture -> board plane mm (y up), then shift so the first inner corner is the board origin
    A = _texture_to_plane(tex.shape[1], tex.shape[0], w_mm, h_mm)
    # board plane (x right, y up) -> camera: board y up maps to -R[:, 1] (OpenCV board y runs down the rows)
    first_corner = np.array([-(cols + 1) / 2 * square_mm + square_mm, (rows + 1) / 2 * square_mm - square_mm])
    shift = np.array([[1, 0, -first_corner[0]], [0, 1, -first_corner[1]], [0, 0, 1.0]])
    M = K.matrix @ np.column_stack([R[:, 0], -R[:, 1], t_mm])
    canvas = np.full((K.height, K.width), 120.0, np.float32)
    warp_patch(canvas, tex, M @ shift @ A, supersample=3)
    rng = np.random.default_rng(seed)
    canvas += rng.normal(0, 2.0, canvas.shape).astype(np.float32)
    return np.clip(canvas, 0, 255).astype(np.uint8)


def board_views(K: CameraIntrinsics, n: int = 10, seed: int = 1) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    views = []
    for i in range(n):
        R = rotation_xyz(rng.uniform(-30, 30), rng.uniform(-30, 30), rng.uniform(-15, 15))
        # place the board's centre near the optical axis at 350-500 mm
        centre_offset = R @ np.array([4 * 20.0, 2.5 * 20.0, 0.0])
        t = np.array([rng.uniform(-30, 30), rng.uniform(-20, 20), rng.uniform(350, 500)]) - centre_offset
        views.append(render_checkerboard(K, R, t, seed=seed * 100 + i))
    return views


def run_python(code: str, *args: str, timeout: float = 60.0):
    import subprocess

    return subprocess.run(
        [sys.executable, "-c", code, *args], cwd=REPO, capture_output=True, text=True, timeout=timeout
    )


def rms(errors) -> float:
    e = np.asarray(errors, float)
    return float(math.sqrt(np.mean(np.sum(e.reshape(len(e), -1) ** 2, axis=1))))


@pytest.fixture
def intr_700() -> CameraIntrinsics:
    """A camera unlike the default guess (fx 700 px, off-centre principal point)."""
    return CameraIntrinsics(fx=700.0, fy=702.0, cx=326.0, cy=236.0, width=640, height=480, source="test")


@pytest.fixture(scope="session")
def vh():
    """The helpers above, for test modules (the suite runs with --import-mode=importlib: no conftest imports)."""
    import types

    return types.SimpleNamespace(
        render_checkerboard=render_checkerboard, board_views=board_views, run_python=run_python, rms=rms, repo=REPO
    )

"""Pinhole camera matrices (OpenGL conventions, column vectors; numpy only)."""

from __future__ import annotations

import numpy as np


def look_at(eye, target, up) -> np.ndarray:
    """World -> eye matrix: the camera at ``eye`` looks at ``target``, -z forward (gluLookAt)."""
    eye, target, up = (np.asarray(v, dtype=np.float64) for v in (eye, target, up))
    f = target - eye
    f /= np.linalg.norm(f)
    s = np.cross(f, up)
    s /= np.linalg.norm(s)
    u = np.cross(s, f)
    m = np.eye(4)
    m[0, :3], m[1, :3], m[2, :3] = s, u, -f
    m[:3, 3] = -m[:3, :3] @ eye
    return m


def perspective(fov_deg: float, aspect: float, near: float, far: float) -> np.ndarray:
    """Eye -> clip matrix with a vertical field of view ``fov_deg`` (gluPerspective)."""
    f = 1.0 / np.tan(np.radians(fov_deg) / 2)
    m = np.zeros((4, 4))
    m[0, 0], m[1, 1] = f / aspect, f
    m[2, 2], m[2, 3] = (far + near) / (near - far), 2 * far * near / (near - far)
    m[3, 2] = -1.0
    return m


def gl_matrix(m: np.ndarray) -> bytes:
    """A 4x4 matrix as the column-major float32 bytes a GLSL ``mat4`` uniform expects."""
    return np.asarray(m, dtype="f4").T.tobytes()

"""Choice of MuJoCo's offscreen OpenGL backend (``MUJOCO_GL``), made in one place.

MuJoCo binds its GL context type when ``mujoco`` is first imported, so the choice must be
made before that import: entry points (the CLI, the test suite, examples) call
`select_gl_backend` first. A user's own ``MUJOCO_GL`` is always respected.
"""

from __future__ import annotations

import os
import subprocess
import sys

from handbridge.errors import GLBackendError

BACKENDS: tuple[str, ...] = ("egl", "osmesa")
"""Headless backends tried in order."""

DEBIAN_PACKAGES: dict[str, str] = {
    "egl": "libegl1 libegl-mesa0 libgl1-mesa-dri libopengl0",
    "osmesa": "libosmesa6",
}

_PROBE = (
    "import mujoco\n"
    "m = mujoco.MjModel.from_xml_string('<mujoco><worldbody/></mujoco>')\n"
    "with mujoco.Renderer(m, 8, 8) as r:\n"
    "    r.render()\n"
)


def probe_gl_backend(backend: str, timeout: float = 60.0) -> bool:
    """Whether offscreen rendering works with ``MUJOCO_GL=backend`` (tried in a subprocess)."""
    env = dict(os.environ, MUJOCO_GL=backend)
    if backend == "osmesa":
        env.setdefault("PYOPENGL_PLATFORM", "osmesa")
    elif backend == "egl":
        env.setdefault("PYOPENGL_PLATFORM", "egl")
    try:
        done = subprocess.run(
            [sys.executable, "-c", _PROBE],
            env=env,
            capture_output=True,
            timeout=timeout,
            check=False,
        )
    except (OSError, subprocess.TimeoutExpired):
        return False
    return done.returncode == 0


def select_gl_backend() -> str:
    """Set ``MUJOCO_GL`` to a working headless backend (EGL first, then OSMesa).

    Returns:
        The backend in force. If ``MUJOCO_GL`` is already set (by the user or an earlier
        call), it is returned unchanged and nothing is probed.

    Raises:
        GLBackendError: when neither backend works; names both and their Debian packages.
    """
    current = os.environ.get("MUJOCO_GL")
    if current:
        return current
    if "mujoco" in sys.modules:
        # Too late to choose: mujoco already bound its context. Report what it has.
        return "default"
    for backend in BACKENDS:
        if probe_gl_backend(backend):
            os.environ["MUJOCO_GL"] = backend
            os.environ.setdefault("PYOPENGL_PLATFORM", backend)
            return backend
    hint = "; ".join(f"{b}: apt-get install {p}" for b, p in DEBIAN_PACKAGES.items())
    raise GLBackendError(
        f"no offscreen OpenGL backend works (tried MUJOCO_GL={', '.join(BACKENDS)}); "
        f"install one ({hint}) or set MUJOCO_GL yourself"
    )


__all__ = ["BACKENDS", "DEBIAN_PACKAGES", "probe_gl_backend", "select_gl_backend"]

"""Which OpenGL backend MuJoCo renders with.

MuJoCo reads the environment variable MUJOCO_GL once, when `mujoco` is first imported
(mujoco/rendering/classic/gl_context.py): `egl` and `osmesa` are headless, anything else (unset,
`glfw`) opens a GLFW context, which needs a display. This module does not import mujoco, so
`choose_gl_backend()` can set the default before it is imported.
"""

from __future__ import annotations

import os
import sys
from collections.abc import MutableMapping

from dbhl.errors import DbhlError

OFFSCREEN_DEFAULT = "egl"
# Debian packages providing each headless backend's library (README "Looking at it").
GL_PACKAGES = {"egl": "libegl1", "osmesa": "libosmesa6"}
_KNOWN = ("", "glfw", "egl", "osmesa", "glx", "cgl", "wgl", "enable", "enabled", "on", "true",
          "1", "disable", "disabled", "off", "false", "0")


def has_display(environ: MutableMapping[str, str] | None = None) -> bool:
    """True where an on-screen window can open: an X or Wayland display, or macOS / Windows."""
    env = os.environ if environ is None else environ
    return bool(env.get("DISPLAY") or env.get("WAYLAND_DISPLAY")) or sys.platform in (
        "darwin", "win32")


def choose_gl_backend(environ: MutableMapping[str, str] | None = None) -> str:
    """Set MUJOCO_GL to `egl` when it is unset and there is no display; return the value in
    effect ("" = MuJoCo's default, GLFW). Has an effect only before mujoco is imported."""
    env = os.environ if environ is None else environ
    value = env.get("MUJOCO_GL", "").strip().lower()
    if value not in _KNOWN:
        raise DbhlError(f"MUJOCO_GL={value!r} is not a MuJoCo GL backend; allowed: egl, osmesa, "
                        "glfw (needs a display)")
    if not value and not has_display(env):
        env["MUJOCO_GL"] = value = OFFSCREEN_DEFAULT
    return value


def backend_in_effect() -> str:
    """The backend MuJoCo picked, read the way MuJoCo reads it (at its import)."""
    return os.environ.get("MUJOCO_GL", "").strip().lower() or "glfw"


def offscreen_hint() -> str:
    """One line on how to get an offscreen GL context."""
    pkgs = ", ".join(f"MUJOCO_GL={k} needs the Debian package {v}" for k, v in GL_PACKAGES.items())
    return f"{pkgs}; set MUJOCO_GL before mujoco is imported"


def mujoco_imported() -> bool:
    return "mujoco" in sys.modules

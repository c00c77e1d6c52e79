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


def import_mujoco() -> None:
    """Import mujoco (which fixes the GL backend) or fail in one line: MuJoCo raises at import
    when MUJOCO_GL names a backend whose library is missing (osmesa without libosmesa6)."""
    try:
        import mujoco  # noqa: F401
    except (ImportError, AttributeError, OSError, RuntimeError) as err:
        first = (str(err).strip().splitlines() or [type(err).__name__])[0]
        raise DbhlError(f"importing mujoco with MUJOCO_GL={backend_in_effect()} failed ({first});"
                        f" {offscreen_hint()}") from None


def check_window_system() -> None:
    """A one-line DbhlError unless GLFW can open windows (the passive viewer needs it)."""
    import warnings

    import glfw

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ok = glfw.init()
    if not ok:
        where = os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY") or "none"
        raise DbhlError(f"cannot open a window on display {where!r} (GLFW failed to "
                        "initialize): pass --video OUT.mp4 to record offscreen")

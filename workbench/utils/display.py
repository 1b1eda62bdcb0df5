"""Can a window open here? Checked before an interactive mode starts, so that a headless machine
gets a line saying what to do instead of a hang (SDL silently falls back to its offscreen
driver) or a half-made dataset.

    require_display("--device keyboard", "use --device scripted --headless")
    require_viewer()                  # before anything is created; rerun_log.spawn_viewer checks again
"""

from __future__ import annotations

import os
import shutil
import socket
import sys
from pathlib import Path

from .errors import WorkbenchError

HEADLESS_SDL_DRIVERS = ("dummy", "offscreen")
VIEWER_PORT = 9876                        # rerun's default


def _answers(family: int, address, timeout: float = 0.5) -> bool:
    try:
        with socket.socket(family, socket.SOCK_STREAM) as s:
            s.settimeout(timeout)
            s.connect(address)
        return True
    except OSError:
        return False


def x_display_answers(display: str) -> bool:
    """Whether an X server accepts a connection at DISPLAY ("[host]:N[.S]"): its Unix socket
    /tmp/.X11-unix/XN (or Linux's abstract one of the same name) for a local display, TCP port
    6000 + N on `host` otherwise. A stale DISPLAY (a closed ssh -X session, an Xvfb that exited)
    names nothing that answers, and SDL would then fall back silently to an offscreen window."""
    host, _, rest = display.rpartition(":")
    number = rest.split(".")[0]
    if not number.isdigit():
        return False
    if host in ("", "unix"):
        path = f"/tmp/.X11-unix/X{number}"
        return _answers(socket.AF_UNIX, path) or (sys.platform.startswith("linux")
                                                  and _answers(socket.AF_UNIX, "\0" + path))
    return _answers(socket.AF_INET, (host, 6000 + int(number)))


def missing_display(sdl: bool = True) -> str | None:
    """Why no window can open here (None if one can). On Linux a window needs an X or Wayland
    display that answers; for pygame's (`sdl`), SDL_VIDEODRIVER=dummy/offscreen means no window is
    shown even if there is one."""
    driver = os.environ.get("SDL_VIDEODRIVER", "").lower()
    if sdl and driver in HEADLESS_SDL_DRIVERS:
        return f"SDL_VIDEODRIVER={driver} shows no window"
    if not sys.platform.startswith("linux"):
        return None
    display, wayland = os.environ.get("DISPLAY"), os.environ.get("WAYLAND_DISPLAY")
    if not (display or wayland):
        return "no display (neither DISPLAY nor WAYLAND_DISPLAY is set)"
    if wayland:
        path = wayland if wayland.startswith("/") else os.path.join(os.environ.get("XDG_RUNTIME_DIR", ""), wayland)
        if _answers(socket.AF_UNIX, path):
            return None
        if not display:
            return f"WAYLAND_DISPLAY={wayland} does not answer (no compositor listens at {path})"
    if not x_display_answers(display):
        return f"DISPLAY={display} does not answer (no X server accepts a connection there: a stale DISPLAY?)"
    return None


def require_display(what: str, instead: str, sdl: bool = True) -> None:
    """WorkbenchError `<what> needs a window, but <why>; <instead>` when no window can open."""
    why = missing_display(sdl)
    if why is not None:
        raise WorkbenchError(f"{what} needs a window, but {why}; {instead}")


def viewer_executable() -> Path | None:
    """The Rerun viewer of the running interpreter's environment (the venv's bin/), which PATH
    may not include (`.venv/bin/workbench ...`); PATH only as a fallback."""
    beside = Path(sys.executable).parent / "rerun"
    if beside.is_file():
        return beside
    found = shutil.which("rerun")
    return Path(found) if found else None


def viewer_listening(port: int = VIEWER_PORT) -> bool:
    """A Rerun viewer already runs here (perhaps forwarded from another machine): spawning just
    connects to it, no window is opened."""
    try:
        socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
        return True
    except OSError:
        return False


def require_viewer(what: str = "spawning the Rerun viewer", instead: str = "use --rerun-save FILE.rrd") -> Path | None:
    """The viewer executable to spawn (None if a viewer already listens), or a WorkbenchError
    if no viewer can be spawned here."""
    if viewer_listening():
        return None
    require_display(what, instead, sdl=False)          # the viewer's window is not SDL's
    exe = viewer_executable()
    if exe is None:
        raise WorkbenchError(f"{what} needs the Rerun viewer, but no `rerun` executable is installed beside "
                             f"{sys.executable} or on PATH; {instead}")
    return exe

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


def missing_display(sdl: bool = True) -> str | None:
    """Why no window can open here (None if one can). On Linux a window needs an X or Wayland
    display; for pygame's (`sdl`), SDL_VIDEODRIVER=dummy/offscreen means no window is shown even
    if there is one."""
    driver = os.environ.get("SDL_VIDEODRIVER", "").lower()
    if sdl and driver in HEADLESS_SDL_DRIVERS:
        return f"SDL_VIDEODRIVER={driver} shows no window"
    if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        return "no display (neither DISPLAY nor WAYLAND_DISPLAY is set)"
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

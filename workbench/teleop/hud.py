"""The operator's window, drawn: camera views with key arrows, sensor bars, time, pose, top view.

Everything here draws onto a `pygame.Surface` from plain values (no world, no session), so a test
renders any state headless (SDL's dummy driver) and looks at the pixels; `draw` returns the
`Element`s it drew (name, rectangle, text).

    ┌ hand view ─────┐┌ front view ────┐┌ status ─────────────┐
    │   key arrows   ││   key arrows   ││ task, episode k / N │
    │                ││                ││ STATE, time left    │
    └────────────────┘└────────────────┘│ loop fps, × real    │
    ┌ tactile ┐┌ proximity ─┐┌ gripper ┐│ TCP, height, contact│
    │ bars    ││ bars       ││ opening ││ top view │ height   │
    │ counts  ││ counts     ││         ││          │ gauge    │
    └─────────┘└────────────┘└─────────┘└─────────────────────┘
      key hints for the state (notice banner and quit prompt over the views)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
import pygame

from ..sim.phases import CONTACT_THRESHOLD_AD
from ..sim.sensors import AD_MAX
from ..sim.world import DISTRACTOR, GRIPPER_MAX

READY, RECORDING, REVIEW = "READY", "RECORDING", "REVIEW"

BG, PANEL, FG, DIM = (24, 26, 30), (50, 52, 58), (230, 230, 230), (140, 140, 150)
RED, GREEN, AMBER, BLUE, SATURATED = (220, 70, 60), (80, 200, 110), (230, 170, 50), (90, 150, 230), (235, 90, 220)

VIEW, MARGIN = 256, 10
SIZE = (2 * VIEW + 3 * MARGIN + 300, VIEW + 264)
BAR_W, BAR_PITCH, BAR_H = 24, 38, 140
KNEE_AD = 25.0                    # rises of a few times the read noise fill a little, the scale compresses above
TICKS_AD = (10, 100, 1000)        # marks of the rise above resting on every bar
TOP_VIEW_X, TOP_VIEW_Y = (0.10, 0.80), (-0.35, 0.35)   # m, world area of the top view (up = +x, left = +y)
GAUGE_Z = 0.40                    # m, top of the height gauge
NOTICE_RECT = pygame.Rect(MARGIN, 96, 2 * VIEW + MARGIN, 44)     # "saved episode_0007", over the views
PROMPT_RECT = pygame.Rect(MARGIN, NOTICE_RECT.bottom + 10, NOTICE_RECT.width, 62)   # "esc again: quit ..."
QUIT_PROMPT = ("esc again: quit and discard this take", "any other key: go on")

MOTION_HINT = "W/S A/D Q/E: move   Z / X: close / open   "       # keyboard only: the SpaceMouse moves itself
WATCH_HINT = "the scripted expert drives   "
HINTS = {
    READY: "space: start recording   r: new scene   + / -: speed   h: help   esc: quit",
    RECORDING: "space: stop   backspace: discard   r: new scene   h: help   esc: quit",
    REVIEW: "enter: save   backspace: discard   m: mark / unmark success   esc: quit",
}
SPACEMOUSE_HINTS = {READY: "right button: start", RECORDING: "right: stop   left: gripper",
                    REVIEW: "right button: save   left: discard"}


class Element(NamedTuple):
    name: str
    rect: pygame.Rect
    text: str = ""


@dataclass
class Frame:
    """What the world shows at this frame."""
    images: dict[str, np.ndarray]                  # camera -> HxWx3 uint8
    arrows: dict[str, list[tuple[str, str, tuple[float, float] | None]]]
    # camera -> (key of +axis, key of -axis, unit direction of +axis in the image, or None along the line of sight)
    tactile: np.ndarray
    tactile_rest: np.ndarray
    proximity: np.ndarray
    proximity_rest: np.ndarray
    gripper_cmd: float                             # m
    opening: float                                 # m, measured
    tcp: np.ndarray                                # m, TCP position in the world
    finger_axis: tuple[float, float]               # xy direction from one fingertip to the other
    height: float                                  # m, TCP above the table
    contacts: dict[str, list[str]]                 # finger -> what it touches
    objects: list[tuple[str, float, float, float]] = field(default_factory=list)   # name, x, y, top z (m)
    time_left_s: float | None = None
    fps: float | None = None
    realtime_factor: float | None = None           # simulated seconds per wall second; None while paused
    channels: dict[str, list[str]] = field(default_factory=dict)   # modality -> link/frame of each channel


@dataclass
class Status:
    """Where the session is."""
    task: str
    episode: int                  # 1-based index of the episode being recorded
    total: int
    state: str = READY
    step: int = 0
    detected: bool = False
    marked: bool | None = None
    speed: float = 1.0
    message: str = ""
    notice: tuple[str, tuple[int, int, int]] | None = None    # "saved episode_0007", green; shown a moment
    confirm_quit: bool = False    # Esc was pressed once while a take is unsaved
    spacemouse: bool = False
    goal: str = ""                # the task's summary: what success means
    watching: bool = False        # the scripted expert drives (--device scripted): no motion keys


@dataclass
class Fonts:
    normal: pygame.font.Font
    small: pygame.font.Font
    big: pygame.font.Font


def make_fonts() -> Fonts:
    pygame.font.init()
    return Fonts(pygame.font.Font(None, 22), pygame.font.Font(None, 18), pygame.font.Font(None, 30))


def bar_fill(count: float, resting: float) -> float:
    """Fill in [0, 1] of a channel's bar: its rise above resting on a log scale,
    log(1 + d / k) / log(1 + d_max / k). On a linear 0..4095 scale the last centimetre of an
    approach (about +120 AD) moves a bar by 4 px; here by a third of it."""
    rise = max(float(count) - float(resting), 0.0)
    full = max(AD_MAX - float(resting), 1.0)
    return min(math.log1p(rise / KNEE_AD) / math.log1p(full / KNEE_AD), 1.0)


def _text(surface, font, text, pos, color=FG, center=False) -> pygame.Rect:
    pos = (int(pos[0]), int(pos[1]))
    image = font.render(text, True, color)
    rect = image.get_rect(midtop=pos) if center else image.get_rect(topleft=pos)
    surface.blit(image, rect)
    return rect


def _arrow(surface, start, end, color, width=2) -> None:
    pygame.draw.line(surface, color, tuple(start), tuple(end), width)
    d = np.subtract(end, start, dtype=float)
    d /= max(np.linalg.norm(d), 1e-9)
    n = np.array([-d[1], d[0]])
    tip = np.asarray(end, dtype=float)
    pygame.draw.polygon(surface, color, [tuple(tip), tuple(tip - 8 * d + 4 * n), tuple(tip - 8 * d - 4 * n)])


def draw_view(surface, fonts, name, image, arrows, x, y) -> list[Element]:
    """One camera image with a compass of the motion keys: which way each key moves the TCP in it."""
    out = [Element(f"view:{name}", pygame.Rect(x, y, VIEW, VIEW))]
    if image is not None:
        surf = pygame.surfarray.make_surface(np.ascontiguousarray(image.transpose(1, 0, 2)))
        surface.blit(pygame.transform.scale(surf, (VIEW, VIEW)), (x, y))
    _text(surface, fonts.small, name, (x + 4, y + 4), AMBER)
    c = np.array([x + VIEW - 46, y + VIEW - 46], dtype=float)
    backdrop = pygame.Surface((88, 88), pygame.SRCALPHA)
    pygame.draw.circle(backdrop, (0, 0, 0, 150), (44, 44), 44)
    surface.blit(backdrop, (int(c[0]) - 44, int(c[1]) - 44))
    depth, drawn = [], []
    for plus, minus, direction in arrows:
        if direction is None:
            depth.append(f"{plus}/{minus}")
            continue
        d = np.asarray(direction, dtype=float)
        # An oblique view can show two axes close together (the front camera: W and A ~30 deg
        # apart); the later arrow is then drawn shorter, so heads and labels do not overlap.
        near = any(abs(float(d @ e)) > math.cos(math.radians(45)) for e in drawn)
        arm, label = (13, 21) if near else (22, 33)
        _arrow(surface, c - arm * d, c + arm * d, AMBER)
        rect = _text(surface, fonts.small, plus, c + label * d - (4, 6), FG)
        _text(surface, fonts.small, minus, c - label * d - (4, 6), DIM)
        out.append(Element(f"arrow:{name}:{plus}", rect, plus))
        drawn.append(d)
    if depth:
        rect = _text(surface, fonts.small, f"{' '.join(depth)}: toward / away", (x + 4, y + VIEW - 18), AMBER)
        out.append(Element(f"depth:{name}", rect, " ".join(depth)))
    return out


SHORT = {"inner": "in", "distal": "d", "middle": "m", "proximal": "p", "center": "", "inward": "in", "outer": "out"}


def channel_labels(names: list[str], modality: str) -> tuple[str, list[str]]:
    """("left", ["c0", ...]): the finger and a short name per channel, from the sensor's link /
    frame names ("left_tactile_cell_0" -> "c0", "left_proximity_1_inner_middle" -> "in-m")."""
    fingers = sorted({n.split("_")[0] for n in names})
    labels = []
    for n in names:
        words = n.split("_")[2:] if n.split("_")[1:2] == [modality] else n.split("_")[1:]
        if words[:1] == ["cell"]:
            labels.append("c" + "".join(words[1:]))
        else:
            labels.append("-".join(w for w in (SHORT.get(w, w) for w in words if not w.isdigit()) if w))
    return "/".join(fingers), labels


def draw_bars(surface, fonts, name, x, y, counts, resting, threshold=None, names=None) -> list[Element]:
    """One bar per channel (rise above resting, log scale) with the channel's name above it (the
    fingertip in the title) and its raw count centred under it."""
    out = []
    finger, labels = channel_labels(names, name) if names else ("", [])
    title = f"{name}, {finger} tip [AD]" if finger else f"{name} [AD]"
    out.append(Element(f"title:{name}", _text(surface, fonts.small, title, (x, y), DIM), title))
    top = y + 34
    for k, (v, rest) in enumerate(zip(counts, resting)):
        bx = x + k * BAR_PITCH
        if k < len(labels):
            rect = _text(surface, fonts.small, labels[k], (bx + BAR_W // 2, y + 17), DIM, center=True)
            out.append(Element(f"label:{name}:{k}", rect, labels[k]))
        bar = pygame.Rect(bx, top, BAR_W, BAR_H)
        pygame.draw.rect(surface, PANEL, bar)
        for tick in TICKS_AD:
            ty = top + BAR_H - int(BAR_H * bar_fill(rest + tick, rest))
            pygame.draw.line(surface, BG, (bx, ty), (bx + BAR_W - 1, ty), 1)
        saturated = v >= AD_MAX
        over = threshold is not None and v - rest > threshold
        h = int(round(BAR_H * bar_fill(v, rest)))
        color = SATURATED if saturated else RED if over else BLUE
        pygame.draw.rect(surface, color, (bx, top + BAR_H - h, BAR_W, h))
        pygame.draw.line(surface, SATURATED, (bx - 2, top), (bx + BAR_W + 1, top), 2)      # the 4095 mark
        if threshold is not None:
            ty = top + BAR_H - int(BAR_H * bar_fill(rest + threshold, rest))
            pygame.draw.line(surface, AMBER, (bx - 2, ty), (bx + BAR_W + 1, ty), 2)
        out.append(Element(f"bar:{name}:{k}", bar))
        if saturated:
            out.append(Element(f"saturated:{name}:{k}", bar, "sat"))
        rect = _text(surface, fonts.small, str(int(v)), (bx + BAR_W // 2, top + BAR_H + 4),
                     SATURATED if saturated else FG, center=True)
        out.append(Element(f"count:{name}:{k}", rect, str(int(v))))
    for tick in TICKS_AD:                          # scale labels left of the first bar
        ty = top + BAR_H - int(BAR_H * bar_fill(resting[0] + tick, resting[0]))
        _text(surface, fonts.small, f"+{tick:g}" if tick < 1000 else "+1k", (x - 30, ty - 6), DIM)
    _text(surface, fonts.small, "sat", (x - 30, top - 6), SATURATED)
    return out


def draw_gripper(surface, fonts, x, y, frame: Frame) -> list[Element]:
    _text(surface, fonts.small, "gripper opening", (x, y), DIM)
    bar = pygame.Rect(x, y + 20, 116, 16)
    pygame.draw.rect(surface, PANEL, bar)
    pygame.draw.rect(surface, GREEN, (x, y + 20, int(bar.w * frame.opening / GRIPPER_MAX), 16))
    cx = x + int(bar.w * frame.gripper_cmd / GRIPPER_MAX)
    pygame.draw.line(surface, AMBER, (cx, y + 17), (cx, y + 39), 2)
    rect = _text(surface, fonts.small, f"{frame.opening * 1000:.0f} mm, cmd {frame.gripper_cmd * 1000:.0f} mm",
                 (x, y + 42), FG)
    return [Element("gripper", bar.union(rect))]


def draw_top_view(surface, fonts, x, y, frame: Frame, size=150) -> list[Element]:
    """The table from above, oriented like the keys (up = +x = W, left = +y = A), and a height gauge."""
    panel = pygame.Rect(x, y, size, size)
    pygame.draw.rect(surface, PANEL, panel)
    _text(surface, fonts.small, "top view   W up, A left", (x, y - 16), DIM)

    def to_px(wx, wy):
        u = (TOP_VIEW_Y[1] - wy) / (TOP_VIEW_Y[1] - TOP_VIEW_Y[0])
        v = (TOP_VIEW_X[1] - wx) / (TOP_VIEW_X[1] - TOP_VIEW_X[0])
        return (x + int(np.clip(u, 0, 1) * (size - 1)), y + int(np.clip(v, 0, 1) * (size - 1)))

    out = []
    for name, ox, oy, _ in frame.objects:
        p = to_px(ox, oy)
        if name == DISTRACTOR:              # in the way, not the task's: grey and unnamed
            pygame.draw.circle(surface, DIM, p, 5)
            out.append(Element(f"{DISTRACTOR}:{len(out)}", pygame.Rect(p[0] - 5, p[1] - 5, 11, 11)))
            continue
        pygame.draw.circle(surface, GREEN, p, 5)
        _text(surface, fonts.small, name, (p[0], p[1] + 6), GREEN, center=True)
    p = np.array(to_px(frame.tcp[0], frame.tcp[1]), dtype=float)
    a = np.array([-frame.finger_axis[1], -frame.finger_axis[0]]) * 9      # world xy -> screen (u = -y, v = -x)
    pygame.draw.line(surface, AMBER, tuple(p - a), tuple(p + a), 3)
    pygame.draw.circle(surface, AMBER, tuple(p), 4)
    out += [Element("top_view", panel), Element("tcp_marker", pygame.Rect(int(p[0]) - 4, int(p[1]) - 4, 9, 9))]
    _text(surface, fonts.small, "robot", (x + size // 2, y + size + 2), DIM, center=True)

    gx = x + size + 30                             # height gauge: 0 (table) .. GAUGE_Z
    gauge = pygame.Rect(gx, y, 8, size)
    pygame.draw.rect(surface, PANEL, gauge)
    for name, _, _, top in frame.objects:
        if name == DISTRACTOR:
            continue
        ty = y + size - int(size * np.clip(top / GAUGE_Z, 0, 1))
        pygame.draw.line(surface, GREEN, (gx - 4, ty), (gx + 12, ty), 2)
    ty = y + size - int(size * np.clip(frame.height / GAUGE_Z, 0, 1))
    pygame.draw.polygon(surface, AMBER, [(gx - 2, ty), (gx - 12, ty - 6), (gx - 12, ty + 6)])
    _text(surface, fonts.small, "z", (gx, y - 16), DIM)
    _text(surface, fonts.small, f"{GAUGE_Z * 100:.0f}", (gx + 12, y - 4), DIM)
    _text(surface, fonts.small, "0 cm", (gx + 12, y + size - 10), DIM)
    out += [Element("height_gauge", gauge), Element("height_marker", pygame.Rect(gx - 12, ty - 6, 11, 13))]
    return out


def draw_status(surface, fonts, x, y, frame: Frame, status: Status) -> list[Element]:
    out = []
    state_color = {READY: AMBER, RECORDING: RED, REVIEW: GREEN}[status.state]
    if frame.time_left_s is None:
        time_text, time_color = f"step {status.step}", FG
    else:
        t = frame.time_left_s
        time_text = f"step {status.step}   {t:.1f} s left"
        time_color = RED if t < 5 else AMBER if t < 10 else FG
    rtf = frame.realtime_factor
    if frame.fps is None:
        rate_text, rate_color = "loop: measuring", DIM
    elif rtf is None:
        rate_text, rate_color = f"loop {frame.fps:.0f} fps   paused at t = 0", DIM
    else:
        slow = rtf < 0.9
        rate_text = f"loop {frame.fps:.0f} fps   x{rtf:.2f} real time" + ("  (slow)" if slow else "")
        rate_color = AMBER if slow else FG
    x_, y_, z_ = (float(v) for v in frame.tcp)
    touching = {side: things for side, things in frame.contacts.items() if things}
    contact = "   ".join(f"{side} {', '.join(things)}" for side, things in touching.items()) or "none"
    marked = "-" if status.marked is None else ("success" if status.marked else "failure")
    lines = [
        ("task", status.task, FG, fonts.big),
        ("episode", f"episode {status.episode} of {status.total}", FG, fonts.normal),
        ("state", status.state, state_color, fonts.big),
        ("time_left", time_text, time_color, fonts.normal),
        ("rate", rate_text, rate_color, fonts.normal),
        ("tcp", f"TCP  x {x_:+.3f}  y {y_:+.3f}  z {z_:.3f} m", FG, fonts.normal),
        ("height", f"height above table {frame.height * 100:.1f} cm", FG, fonts.normal),
        ("contact", f"contact: {contact}", GREEN if touching else DIM, fonts.normal),
        ("success", f"task success: {'yes' if status.detected else 'no'}   marked: {marked}",
         GREEN if status.detected else DIM, fonts.normal),
        ("speed", f"speed x{status.speed:g}", FG, fonts.normal),
        ("message", status.message, AMBER, fonts.normal),
    ]
    goal = wrap(fonts.small, f"goal: {status.goal}", SIZE[0] - x - MARGIN) if status.goal else []
    lines[1:1] = [(f"goal:{k}", text, DIM, fonts.small) for k, text in enumerate(goal)]
    for name, text, color, font in lines:
        rect = _text(surface, font, text, (x, y), color)
        out.append(Element(name, rect, text))
        y += font.get_height() + 3
    return out


def draw_banner(surface, fonts, text, color, rect, name, second: str = "") -> Element:
    """A framed line over the views (and a smaller second line); the text is shrunk to the
    normal font where the big one would run past the frame."""
    shade = pygame.Surface(rect.size, pygame.SRCALPHA)
    shade.fill((0, 0, 0, 200))
    surface.blit(shade, rect)
    pygame.draw.rect(surface, color, rect, 2)
    font = fonts.big if fonts.big.size(text)[0] <= rect.width - 16 else fonts.normal
    _text(surface, font, text, (rect.centerx, rect.y + 11), color, center=True)
    if second:
        _text(surface, fonts.normal, second, (rect.centerx, rect.y + 38), color, center=True)
    return Element(name, rect, f"{text}   {second}" if second else text)


def wrap(font, text: str, width: int) -> list[str]:
    """`text` in lines no wider than `width` pixels, broken at spaces."""
    lines, line = [], ""
    for word in text.split():
        trial = f"{line} {word}".strip()
        if line and font.size(trial)[0] > width:
            lines.append(line)
            line = word
        else:
            line = trial
    return lines + ([line] if line else [])


def draw(surface, fonts: Fonts, frame: Frame, status: Status,
         help_rows: list[tuple[str, str]] | None = None) -> list[Element]:
    """The whole window; `help_rows` (key, what) shows the help overlay."""
    surface.fill(BG)
    out = []
    for k, name in enumerate(frame.arrows or frame.images):
        out += draw_view(surface, fonts, name, frame.images.get(name), frame.arrows.get(name, []),
                         MARGIN + k * (VIEW + MARGIN), MARGIN)
    y = VIEW + 2 * MARGIN
    tactile_x = 40
    proximity_x = tactile_x + 3 * BAR_PITCH + 30
    out += draw_bars(surface, fonts, "tactile", tactile_x, y, frame.tactile, frame.tactile_rest, CONTACT_THRESHOLD_AD,
                     frame.channels.get("tactile"))
    out += draw_bars(surface, fonts, "proximity", proximity_x, y, frame.proximity, frame.proximity_rest,
                     names=frame.channels.get("proximity"))
    out += draw_gripper(surface, fonts, proximity_x + 6 * BAR_PITCH, y, frame)
    _text(surface, fonts.small, f"bars: rise above resting, log scale   amber: contact (rest + {CONTACT_THRESHOLD_AD})"
          "   magenta: saturated (4095)", (MARGIN, y + BAR_H + 58), DIM)
    sx = 2 * VIEW + 3 * MARGIN
    out += draw_status(surface, fonts, sx, MARGIN + 2, frame, status)
    out += draw_top_view(surface, fonts, sx + 10, y + 40, frame)
    moving = status.state != REVIEW and not status.spacemouse and not status.watching
    hint = (MOTION_HINT if moving else WATCH_HINT if status.watching else "") + HINTS[status.state] + (
        f"   |   {SPACEMOUSE_HINTS[status.state]}" if status.spacemouse else "")
    hint_color = GREEN if status.state == REVIEW else DIM
    out.append(Element("hints", _text(surface, fonts.normal, hint, (MARGIN, SIZE[1] - 24), hint_color), hint))
    if status.notice is not None:
        out.append(draw_banner(surface, fonts, status.notice[0], status.notice[1], NOTICE_RECT, "notice"))
    if status.confirm_quit:
        out.append(draw_banner(surface, fonts, QUIT_PROMPT[0], RED, PROMPT_RECT, "confirm_quit", QUIT_PROMPT[1]))
    if help_rows:
        overlay = pygame.Surface(SIZE, pygame.SRCALPHA)
        overlay.fill((0, 0, 0, 215))
        surface.blit(overlay, (0, 0))
        for k, (key, what) in enumerate(help_rows):
            _text(surface, fonts.normal, key, (30, 20 + 21 * k), AMBER)
            _text(surface, fonts.normal, what, (200, 20 + 21 * k))
        out.append(Element("help", pygame.Rect((0, 0), SIZE)))
    return out

"""The operator's window drawn headless (SDL's dummy driver) from known states: the pixels and the
elements it reports must show what an operator needs."""

import numpy as np
import pygame
import pytest

from workbench.record.collect import make_world
from workbench.teleop import hud
from workbench.teleop.hud import AMBER, BLUE, GREEN, RED, REVIEW, SATURATED, Frame, Status
from workbench.teleop.window import LoopRate, key_arrows

TACTILE_REST = np.array([312.0, 296.0, 325.0])
PROXIMITY_REST = np.array([206.0, 190.0, 214.0, 181.0, 199.0, 226.0])


def _frame(**changes) -> Frame:
    image = np.full((16, 16, 3), 90, np.uint8)
    values = dict(
        images={"hand": image, "front": image},
        arrows={"hand": [("W", "S", (0.0, 1.0)), ("A", "D", (1.0, 0.0)), ("Q", "E", None)],
                "front": [("W", "S", (0.9, 0.4)), ("A", "D", (0.9, -0.3)), ("Q", "E", (0.0, -1.0))]},
        tactile=TACTILE_REST + 2, tactile_rest=TACTILE_REST, proximity=PROXIMITY_REST + 3,
        proximity_rest=PROXIMITY_REST, gripper_cmd=0.14, opening=0.14, tcp=np.array([0.5, 0.0, 0.3]),
        finger_axis=(0.0, 1.0), height=0.3, contacts={"left": [], "right": []}, objects=[("cup", 0.55, 0.1, 0.1)],
        time_left_s=30.0, fps=30.0, realtime_factor=1.0)
    values.update(changes)
    return Frame(**values)


def _render(frame: Frame, status: Status | None = None):
    pygame.display.init()
    surface = pygame.Surface(hud.SIZE)
    elements = hud.draw(surface, hud.make_fonts(), frame, status or Status("PickCup", 7, 50, state="RECORDING"))
    return surface, {e.name: e for e in elements}


def _fill_px(surface, bar: pygame.Rect, color) -> int:
    """Rows of a bar's centre column drawn in `color`."""
    return sum(tuple(surface.get_at((bar.centerx, y)))[:3] == color for y in range(bar.top, bar.bottom))


def _has(surface, rect: pygame.Rect, color) -> bool:
    return any(tuple(surface.get_at((x, y)))[:3] == color for x in range(rect.left, rect.right)
               for y in range(rect.top, rect.bottom))


def test_the_last_centimetre_of_approach_moves_the_proximity_bars_visibly():
    # Measured in a keyboard session: 206 -> 323 AD within the last centimetre (4 px on the old 0..4095 bars).
    fills = {}
    for rise in (3, 40, 117, 1000):
        surface, el = _render(_frame(proximity=PROXIMITY_REST + rise))
        fills[rise] = _fill_px(surface, el["bar:proximity:0"].rect, BLUE)
    assert fills[3] <= 6                            # read noise at rest barely fills
    assert fills[117] - fills[3] >= 40              # the approach moves the bar by a third of its height
    assert fills[3] < fills[40] < fills[117] < fills[1000] < hud.BAR_H


def test_saturation_and_contact_are_marked():
    proximity = PROXIMITY_REST.copy()
    proximity[3] = 4095
    tactile = TACTILE_REST + [0, 400, 0]            # cell 1 beyond the 150 AD contact threshold
    surface, el = _render(_frame(proximity=proximity, tactile=tactile))
    assert "saturated:proximity:3" in el and not any(f"saturated:proximity:{k}" in el for k in (0, 1, 2, 4, 5))
    assert _fill_px(surface, el["bar:proximity:3"].rect, SATURATED) == hud.BAR_H
    assert _fill_px(surface, el["bar:tactile:1"].rect, RED) > 40 and _fill_px(surface, el["bar:tactile:0"].rect, RED) == 0


def test_each_bar_has_one_raw_count_aligned_under_it():
    tactile, proximity = np.array([336, 2321, 4095]), np.array([1554, 4095, 3217, 999, 3333, 4000])
    _, el = _render(_frame(tactile=tactile, proximity=proximity))
    for name, values in (("tactile", tactile), ("proximity", proximity)):
        counts = [el[f"count:{name}:{k}"] for k in range(len(values))]
        assert [c.text for c in counts] == [str(v) for v in values]
        assert len({c.rect.top for c in counts}) == 1                    # one row
        for k, c in enumerate(counts):
            assert abs(c.rect.centerx - el[f"bar:{name}:{k}"].rect.centerx) <= 1
            if k:
                assert c.rect.left - counts[k - 1].rect.right >= 3       # never run together


def test_status_shows_time_left_loop_rate_pose_height_and_contact():
    surface, el = _render(_frame(time_left_s=7.5, fps=14.6, realtime_factor=0.49, tcp=np.array([0.512, -0.034, 0.123]),
                                 height=0.123, contacts={"left": ["cup"], "right": []}))
    assert "7.5 s left" in el["time_left"].text and _has(surface, el["time_left"].rect, AMBER)
    assert el["rate"].text == "loop 15 fps   x0.49 real time  (slow)" and _has(surface, el["rate"].rect, AMBER)
    assert el["tcp"].text == "TCP  x +0.512  y -0.034  z 0.123 m"
    assert el["height"].text == "height above table 12.3 cm"
    assert el["contact"].text == "contact: left cup" and _has(surface, el["contact"].rect, GREEN)
    _, el = _render(_frame(realtime_factor=None))
    assert el["rate"].text == "loop 30 fps   paused at t = 0"


def test_key_arrows_point_the_way_the_keys_move():
    _, el = _render(_frame())
    w, a = el["arrow:hand:W"].rect, el["arrow:hand:A"].rect
    assert w.centery - a.centery > 20 and a.centerx - w.centerx > 20      # W down, A right in the hand view
    assert "depth:hand" in el and "arrow:hand:Q" not in el
    _, el = _render(_frame(arrows={"hand": [("W", "S", (0.0, -1.0)), ("A", "D", (-1.0, 0.0))], "front": []}))
    w, a = el["arrow:hand:W"].rect, el["arrow:hand:A"].rect
    assert a.centery - w.centery > 20 and w.centerx - a.centerx > 20


def test_key_arrows_from_the_cameras_at_home():
    world = make_world(16)
    try:
        world.reset(0)
        hand = {plus: d for plus, _, d in key_arrows(world, world.cameras["hand"])}
        front = {plus: d for plus, _, d in key_arrows(world, world.cameras["front"])}
    finally:
        world.close()
    assert hand["W"][1] > 0.95 and hand["A"][0] > 0.95 and hand["Q"] is None   # +x down, -y left: seen in a session
    assert front["Q"][1] < -0.95                                               # up is up in the front view


def test_top_view_and_height_gauge_follow_the_tcp():
    marks = {}
    for x, y, z in ((0.3, 0.0, 0.05), (0.6, 0.0, 0.05), (0.6, 0.2, 0.3)):
        _, el = _render(_frame(tcp=np.array([x, y, z]), height=z))
        marks[(x, y, z)] = el["tcp_marker"].rect.center, el["height_marker"].rect.centery
    (near, low), (far, _), (left, high) = marks.values()
    assert near[1] - far[1] > 50 and abs(near[0] - far[0]) <= 1      # +x (W) is up
    assert far[0] - left[0] > 30                                     # +y (A) is left
    assert low - high > 80                                           # higher TCP, higher marker


def test_review_hints_notice_and_quit_prompt():
    status = Status("PickCup", 7, 50, state=REVIEW, spacemouse=True, notice=("saved episode_0007", GREEN),
                    confirm_quit=True)
    surface, el = _render(_frame(), status)
    for hint in ("enter: save", "backspace: discard", "m: mark / unmark success", "right button: save"):
        assert hint in el["hints"].text
    assert el["notice"].text == "saved episode_0007" and _has(surface, el["notice"].rect, GREEN)
    assert "esc again" in el["confirm_quit"].text and _has(surface, el["confirm_quit"].rect, RED)
    _, el = _render(_frame())
    assert "notice" not in el and "confirm_quit" not in el and "enter: save" not in el["hints"].text


def test_hints_name_the_motion_keys_and_the_goal_and_prompts_fit_their_frame():
    status = Status("PickCup", 1, 50, state="RECORDING", confirm_quit=True,
                    goal="grasp the white cup around its wall and lift it by >= 10 cm")
    surface, el = _render(_frame(), status)
    assert el["hints"].text.startswith("W/S A/D Q/E: move   Z / X: close / open   space: stop")
    assert el["hints"].rect.right <= hud.SIZE[0]
    goal = [e for name, e in el.items() if name.startswith("goal:")]
    assert " ".join(e.text for e in goal) == "goal: grasp the white cup around its wall and lift it by >= 10 cm"
    assert len(goal) == 2 and all(e.rect.right <= hud.SIZE[0] - hud.MARGIN for e in goal)     # wrapped, not cut
    fonts = hud.make_fonts()
    box = el["confirm_quit"].rect
    for text, font in ((hud.QUIT_PROMPT[0], fonts.big), (hud.QUIT_PROMPT[1], fonts.normal)):
        assert font.size(text)[0] <= box.width - 16                 # the prompt no longer runs past its box
    _, el = _render(_frame(), Status("PickCup", 1, 50, state="RECORDING", spacemouse=True))
    assert "W/S" not in el["hints"].text and "right: stop" in el["hints"].text
    _, el = _render(_frame(), Status("PickCup", 1, 50, state="RECORDING", watching=True))     # --device scripted
    assert el["hints"].text.startswith("the scripted expert drives   space: stop")


def test_close_compass_arrows_keep_their_heads_and_labels_apart():
    """The front camera sees +x and +y about 30 degrees apart (W at 19, A at -13 degrees)."""
    arrows = {"hand": [("W", "S", (0.0, 1.0)), ("A", "D", (1.0, 0.0)), ("Q", "E", None)],
              "front": [("W", "S", (0.94, 0.33)), ("A", "D", (0.98, -0.22)), ("Q", "E", (0.01, -1.0))]}
    _, el = _render(_frame(arrows=arrows))
    w, a = el["arrow:front:W"].rect, el["arrow:front:A"].rect
    assert not w.colliderect(a)
    centre = np.array(el["view:front"].rect.bottomright) - 46
    assert np.linalg.norm(np.array(a.center) - centre) < np.linalg.norm(np.array(w.center) - centre) - 6   # A shorter
    hw, ha = el["arrow:hand:W"].rect, el["arrow:hand:A"].rect          # 90 degrees apart: both full length
    hc = np.array(el["view:hand"].rect.bottomright) - 46
    assert abs(np.linalg.norm(np.array(hw.center) - hc) - np.linalg.norm(np.array(ha.center) - hc)) < 3


def test_bars_name_their_fingertip_and_channel():
    channels = {"tactile": [f"left_tactile_cell_{k}" for k in range(3)],
                "proximity": ["left_proximity_0_inner_distal", "left_proximity_1_inner_middle",
                              "left_proximity_2_inner_proximal", "left_proximity_3_tip_center",
                              "left_proximity_4_tip_inward", "left_proximity_5_outer"]}
    _, el = _render(_frame(channels=channels))
    assert el["title:tactile"].text == "tactile, left tip [AD]" and el["title:proximity"].text == "proximity, left tip [AD]"
    assert [el[f"label:tactile:{k}"].text for k in range(3)] == ["c0", "c1", "c2"]
    assert [el[f"label:proximity:{k}"].text for k in range(6)] == ["in-d", "in-m", "in-p", "tip", "tip-in", "out"]
    for m, n in (("tactile", 3), ("proximity", 6)):
        for k in range(n):                       # each name above its own bar, none over the next
            label, bar = el[f"label:{m}:{k}"].rect, el[f"bar:{m}:{k}"].rect
            assert label.bottom <= bar.top and abs(label.centerx - bar.centerx) <= 1
            assert k == n - 1 or label.right < el[f"label:{m}:{k + 1}"].rect.left
    assert not el["title:tactile"].rect.colliderect(el["title:proximity"].rect)


def test_loop_rate_and_real_time_factor():
    rate = LoopRate(control_hz=30)
    assert rate.fps is None
    for k in range(16):                          # 15 frames/s, one control step each: half real time
        rate.tick(k / 15, k)
    assert rate.fps == pytest.approx(15) and rate.realtime_factor == pytest.approx(0.5)
    for k in range(16, 60):                      # READY: frames go on, simulated time does not
        rate.tick(k / 30, 15)
    assert rate.fps == pytest.approx(30) and rate.realtime_factor is None
    for k in range(60, 66):                      # recording again at full speed: real time, not an average
        rate.tick(k / 30, 15 + k - 59)           # with the paused frames before (which gave x0.04)
    assert rate.fps == pytest.approx(30) and rate.realtime_factor == pytest.approx(1.0)


def test_the_top_view_shows_distractors_grey_and_unnamed_beside_the_task_object():
    objects = [("cup", 0.55, 0.1, 0.1), ("distractor", 0.40, -0.2, 0.05), ("distractor", 0.70, 0.25, 0.08)]
    surface, el = _render(_frame(objects=objects))
    marks = [el[f"distractor:{k}"].rect for k in range(2)]
    assert all(_has(surface, m, hud.DIM) and not _has(surface, m, GREEN) for m in marks)
    assert marks[0].centery > marks[1].centery and marks[0].centerx > marks[1].centerx   # +x up, +y left
    clean, _ = _render(_frame())
    gauge = el["height_gauge"].rect.inflate(8, 0)                 # only the task object's top on the gauge
    pixels = [(x, y) for x in range(gauge.left, gauge.right) for y in range(gauge.top, gauge.bottom)]
    assert _has(surface, gauge, GREEN) and [surface.get_at(p) for p in pixels] == [clean.get_at(p) for p in pixels]


def test_the_world_lists_its_distractors_from_above(world):
    from workbench.tasks import load_task

    world.reset(11, load_task("pick_cup_distractors").build)
    names = [name for name, *_ in world.objects_from_above()]
    assert world.distractors and names == ["object"] + ["distractor"] * len(world.distractors)

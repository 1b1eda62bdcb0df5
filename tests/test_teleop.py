"""Teleoperation: the pygame window driven by injected key events, and the SpaceMouse parsing."""

import json
import struct
from pathlib import Path

import numpy as np
import pygame
import pytest

from workbench.cli import collect_summary_line, main
from workbench.data.dataset import load_dataset
from workbench.devices.spacemouse import (RawState, SpaceMouseConfig, SpaceMouseDevice, axes_to_twist, parse_axis_map,
                                          parse_report)
from workbench.record.collect import CollectConfig
from workbench.teleop import hud
from workbench.teleop.session import collect_teleop
from workbench.utils.errors import WorkbenchError


def _key(key, down=True):
    pygame.event.post(pygame.event.Event(pygame.KEYDOWN if down else pygame.KEYUP, key=key))


def _script(events):
    """frame -> list of (key, down) to post before that frame."""
    def hook(frame):
        for key, down in events.get(frame, []):
            _key(key, down)
    return hook


def test_key_presses_move_the_robot_and_save_an_episode(tmp_path):
    cfg = CollectConfig(task="pick_cup", out=tmp_path / "ds", episodes=1, device="keyboard", image_size=16)
    script = {
        2: [(pygame.K_h, True)], 3: [(pygame.K_h, True)],          # help overlay on and off
        5: [(pygame.K_SPACE, True)],                               # start recording (frame 5)
        6: [(pygame.K_e, True)], 36: [(pygame.K_e, False)],        # down for 30 steps
        37: [(pygame.K_w, True)], 67: [(pygame.K_w, False)],       # +x for 30 steps
        80: [(pygame.K_SPACE, True)],                              # stop
        82: [(pygame.K_RETURN, True)],                             # save
    }
    summary = collect_teleop(cfg, realtime=False, frame_hook=_script(script), max_frames=200)
    assert summary["saved"] == 1 and summary["episodes"] == 1
    (ep,) = load_dataset(tmp_path / "ds").episodes
    assert ep.record["device"] == "keyboard" and ep.record["success"] is False
    assert ep.length == 80 - 5        # one control step per recorded frame
    dz = ep.state[36, 2] - ep.state[0, 2]
    dx = ep.state[-1, 0] - ep.state[36, 0]
    assert dz == pytest.approx(-0.06, abs=0.008)          # 0.06 m/s for 1 s, downwards
    assert dx == pytest.approx(0.06, abs=0.008)
    assert abs(ep.state[-1, 1] - ep.state[0, 1]) < 0.003


def test_discard_and_reset_move_on_to_new_scenes(tmp_path):
    cfg = CollectConfig(task="pick_cup", out=tmp_path / "ds", episodes=1, device="keyboard", image_size=16)
    script = {
        2: [(pygame.K_SPACE, True)], 10: [(pygame.K_BACKSPACE, True)],     # record a little, discard
        12: [(pygame.K_r, True)],                                           # reset without recording
        14: [(pygame.K_SPACE, True)], 20: [(pygame.K_SPACE, True)],
        21: [(pygame.K_m, True)], 22: [(pygame.K_RETURN, True)],            # marked a success, saved
    }
    summary = collect_teleop(cfg, realtime=False, frame_hook=_script(script), max_frames=100)
    assert summary["saved"] == 1 and summary["discarded"] == 1 and summary["aborted"] == summary["failures"] == 0
    index = json.loads((tmp_path / "ds" / "index.json").read_text())
    assert index["episodes"][0]["seed"] == 2 and index["episodes"][0]["success"] is True
    assert not list((tmp_path / "ds").glob(".tmp-*"))


def test_m_marks_and_a_second_m_unmarks(tmp_path, monkeypatch):
    """m marks the opposite of the detected success; m again takes the mark back (the HUD shows
    no mark), so the saved verdict is the detection again (here: no success, the arm never moved)."""
    from workbench.teleop.window import TeleopWindow
    marks, draw = [], TeleopWindow.draw
    monkeypatch.setattr(TeleopWindow, "draw", lambda self, frame, status: (marks.append(status.marked),
                                                                           draw(self, frame, status))[1])
    cfg = CollectConfig(task="pick_cup", out=tmp_path / "ds", episodes=2, device="keyboard", image_size=16)
    script = {2: [(pygame.K_SPACE, True)], 6: [(pygame.K_SPACE, True)],
              7: [(pygame.K_m, True)], 8: [(pygame.K_m, True)], 9: [(pygame.K_RETURN, True)],      # unmarked
              12: [(pygame.K_SPACE, True)], 16: [(pygame.K_SPACE, True)],
              17: [(pygame.K_m, True)], 18: [(pygame.K_RETURN, True)]}                              # marked
    summary = collect_teleop(cfg, realtime=False, frame_hook=_script(script), max_frames=60)
    assert summary["saved"] == 2
    index = json.loads((tmp_path / "ds" / "index.json").read_text())
    assert [e["success"] for e in index["episodes"]] == [False, True]
    assert marks[7:9] == [True, None] and marks[17] is True           # marked, unmarked; marked


def test_the_save_that_completes_the_dataset_is_shown_before_the_window_closes(tmp_path, monkeypatch):
    from workbench.teleop.window import TeleopWindow
    notices, draw = [], TeleopWindow.draw
    monkeypatch.setattr(TeleopWindow, "draw", lambda self, frame, status: (notices.append(status.notice),
                                                                           draw(self, frame, status))[1])
    cfg = CollectConfig(task="pick_cup", out=tmp_path / "ds", episodes=1, device="keyboard", image_size=16)
    script = {2: [(pygame.K_SPACE, True)], 5: [(pygame.K_SPACE, True)], 6: [(pygame.K_RETURN, True)]}
    summary = collect_teleop(cfg, realtime=False, frame_hook=_script(script), max_frames=30)
    assert summary["saved"] == 1
    assert notices[-1] == ("saved episode_0000: all 1 episodes recorded", hud.GREEN)


def test_quitting_mid_episode_saves_nothing(tmp_path):
    cfg = CollectConfig(task="pick_cup", out=tmp_path / "ds", episodes=2, device="keyboard", image_size=16)
    script = {1: [(pygame.K_SPACE, True)], 8: [(pygame.K_ESCAPE, True)], 9: [(pygame.K_ESCAPE, True)]}
    summary = collect_teleop(cfg, realtime=False, frame_hook=_script(script), max_frames=50)
    assert summary["episodes"] == 0 and summary["aborted"] == 1 and not list((tmp_path / "ds").glob("episode_*"))
    assert not list((tmp_path / "ds").glob(".tmp-*"))


def _banner_color(rect: pygame.Rect):
    """The colour of a banner's frame in what the window shows now."""
    return tuple(pygame.display.get_surface().get_at((rect.x, rect.centery)))[:3]


def test_esc_asks_once_and_a_save_is_confirmed_on_screen(tmp_path):
    cfg = CollectConfig(task="pick_cup", out=tmp_path / "ds", episodes=2, device="keyboard", image_size=16)
    seen = {}
    script = {2: [(pygame.K_SPACE, True)], 6: [(pygame.K_ESCAPE, True)],      # recording; esc asks
              8: [(pygame.K_SPACE, True)],                                   # any other key: go on (and stop)
              10: [(pygame.K_RETURN, True)],                                 # save: the session went on
              14: [(pygame.K_SPACE, True)], 16: [(pygame.K_ESCAPE, True)], 17: [(pygame.K_ESCAPE, True)]}
    hook = _script(script)

    def look(frame):
        if frame in (5, 8, 10, 12):
            seen[frame] = (_banner_color(hud.PROMPT_RECT), _banner_color(hud.NOTICE_RECT))
        hook(frame)

    summary = collect_teleop(cfg, realtime=False, frame_hook=look, max_frames=60)
    assert summary["saved"] == 1 and summary["aborted"] == 1 and summary["discarded"] == 0
    assert seen[5][0] != hud.RED and seen[5][1] != hud.GREEN     # the camera views, nothing over them
    assert seen[8][0] == hud.RED and seen[10][0] != hud.RED      # the question, until another key answers it
    assert seen[12][1] == hud.GREEN                              # "saved episode_0000", still there 2 frames on
    assert [p.name for p in (tmp_path / "ds").glob("episode_*")] == ["episode_0000"]


def test_spacemouse_missing_is_refused_before_the_window_opens(tmp_path, monkeypatch, capsys):
    import workbench.devices.spacemouse as spacemouse
    import workbench.teleop.session as teleop

    def must_not_run(*args, **kwargs):
        raise AssertionError("opened before the device was checked")

    monkeypatch.setattr(spacemouse, "find_hidraw", lambda: None)
    monkeypatch.setattr("workbench.utils.display.missing_display", lambda sdl=True: None)   # as if a display were there
    monkeypatch.setattr(teleop, "TeleopWindow", must_not_run)
    monkeypatch.setattr(teleop, "make_world", must_not_run)
    assert main(["collect", "--task", "pick_cup", "--device", "spacemouse", "--episodes", "1",
                 "--out", str(tmp_path / "ds")]) == 2
    assert "no SpaceMouse found" in capsys.readouterr().err
    assert not (tmp_path / "ds").exists()


def test_a_spacemouse_this_user_may_not_read_gets_the_udev_rule(monkeypatch):
    import errno
    import os

    from workbench.devices.spacemouse import UDEV_RULE, HidrawReader

    def denied(path, flags):
        raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), path)
    monkeypatch.setattr(os, "open", denied)
    with pytest.raises(WorkbenchError) as e:
        HidrawReader(Path("/dev/hidraw3"))
    assert "/dev/hidraw3 (Permission denied): the SpaceMouse is there but this user may not read it" in str(e.value)
    assert UDEV_RULE in str(e.value) and "udevadm trigger" in str(e.value) and "256f" in UDEV_RULE


def test_exit_summary_counts_each_kind_of_unsaved_take_with_plurals():
    teleop = {"out": "d", "task": "pick_cup", "episodes": 1, "added": 1, "saved": 1, "discarded": 2,
              "failures": 0, "aborted": 1}
    assert collect_summary_line(teleop) == ("d: 1 pick_cup episode (1 added, 2 takes discarded by the operator, "
                                           "1 unsaved take aborted at exit)")
    scripted = {"out": "d", "task": "move_pen", "episodes": 3, "added": 2, "failures": 1}
    assert collect_summary_line(scripted) == "d: 3 move_pen episodes (2 added, 1 failed expert attempt discarded)"


# --- SpaceMouse ---------------------------------------------------------------------------

# Recorded-style input reports of a SpaceMouse (vendor 0x256F): id 1 = 6 int16 axes, id 3 = buttons.
PUSH_DOWN = struct.pack("<B6h", 1, 0, 0, 350, 0, 0, 0)           # cap pressed down fully
TILT_AND_SLIDE = struct.pack("<B6h", 1, 175, -700, 10, 0, 0, 120)
SPLIT_TRANSLATION = struct.pack("<B3h", 1, 35, 0, 0)             # older models: translation only...
SPLIT_ROTATION = struct.pack("<B3h", 2, 0, 0, -350)              # ...and rotation in report 2
RIGHT_BUTTON = bytes([3, 0b10])
RELEASE = bytes([3, 0])


def test_report_parsing():
    s = parse_report(TILT_AND_SLIDE, RawState())
    np.testing.assert_allclose(s.axes, [0.5, -1.0, 10 / 350, 0, 0, 120 / 350])   # scaled, clipped to [-1, 1]
    s = parse_report(SPLIT_ROTATION, parse_report(SPLIT_TRANSLATION, RawState()))
    np.testing.assert_allclose(s.axes, [0.1, 0, 0, 0, 0, -1.0])
    s = parse_report(RIGHT_BUTTON, s)
    assert s.buttons == 2 and s.axes[5] == -1.0
    assert parse_report(bytes([7, 1, 2]), s) is s                   # unknown report ids are ignored


def test_axis_mapping_with_dead_zone_and_scaling():
    cfg = SpaceMouseConfig()
    twist = axes_to_twist(np.array([0.05, 0, 1.0, 0, 0, 0]), cfg)    # x inside the dead zone
    np.testing.assert_allclose(twist, [0, 0, -cfg.linear, 0, 0, 0])  # pushing down moves the TCP down
    twist = axes_to_twist(np.array([1.0, 0.54, 0, 0, 1.0, 0]), cfg)
    assert twist[0] == pytest.approx(cfg.linear * (0.54 - cfg.dead_zone) / (1 - cfg.dead_zone))
    assert twist[1] == pytest.approx(cfg.linear) and twist[3] == pytest.approx(cfg.angular)
    assert parse_axis_map("-x,y,z,rx,ry,rz")[0] == (0, -1.0)
    with pytest.raises(WorkbenchError, match="unknown axis 'w'"):
        SpaceMouseConfig(axis_map="w,y,z,rx,ry,rz")
    with pytest.raises(WorkbenchError, match="expected 6"):
        parse_axis_map("x,y")


class FakeHid:
    """Replays byte reports like the raw-HID reader: each poll drains what arrived since the last."""

    def __init__(self, schedule):
        self.schedule, self.frame, self.state = schedule, 0, RawState()

    def poll(self):
        for report in self.schedule.get(self.frame, []):
            self.state = parse_report(report, self.state)
        self.frame += 1
        return self.state

    def close(self):
        pass


def test_spacemouse_device_edges_and_gripper_toggle():
    dev = SpaceMouseDevice(FakeHid({0: [RIGHT_BUTTON], 1: [RELEASE], 2: [bytes([3, 1])], 3: [PUSH_DOWN]}))
    dev.poll()
    assert dev.pop_presses() == ["right"]
    dev.poll()
    dev.poll()
    assert dev.pop_presses() == ["left"] and dev.pop_presses() == []
    dev.toggle_gripper()
    cmd = dev.get_action(None)
    assert cmd.twist[2] == pytest.approx(-dev.config.linear) and cmd.gripper < 0.14   # closing ramp


def test_spacemouse_session_records_with_buttons(tmp_path):
    # Poll order: two polls per recorded frame (window + get_action), one otherwise.
    reader = FakeHid({1: [RIGHT_BUTTON], 2: [RELEASE, PUSH_DOWN]})
    cfg = CollectConfig(task="pick_cup", out=tmp_path / "ds", episodes=1, device="spacemouse", image_size=16)
    hook = _script({40: [(pygame.K_SPACE, True)], 42: [(pygame.K_RETURN, True)]})
    summary = collect_teleop(cfg, realtime=False, frame_hook=hook, max_frames=80, spacemouse_reader=reader)
    assert summary["saved"] == 1
    (ep,) = load_dataset(tmp_path / "ds", images=False).episodes
    assert ep.record["device"] == "spacemouse"
    assert ep.state[-1, 2] < ep.state[0, 2] - 0.05                 # pushed down: the TCP went down

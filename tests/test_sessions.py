"""`between_sessions`: what a lab's day fixes stays as the file sets it in the demonstrations."""

import re
import shutil

import pytest

from workbench.tasks import load_task, load_task_file, task_list
from workbench.tasks.sessions import in_demonstration_session
from workbench.utils.errors import WorkbenchError
from workbench.utils.paths import TASKS_DIR


def _record(task, world, seed: int) -> dict:
    world.reset(seed, task.build)
    record = task.describe_variant(world)
    return {k: v for k, v in record.items() if k not in ("derived", "session")} | {
        "objects": task.describe_objects(world)}


def test_demonstrations_are_recorded_on_one_day_and_evaluations_on_any(world):
    sessions, variant = load_task("pick_cup_sessions"), load_task("pick_cup_real")
    for seed in (0, 49, 3000):                           # demonstrations and the probes' demonstrations
        assert in_demonstration_session(seed)
        rec = _record(sessions, world, seed)
        assert {"object.color", "riser", "object.mass"} <= set(rec["vary"])    # the objects vary per episode
        assert "light" not in rec["cell"] and "table_color" not in rec["cell"]     # the room is the clean scene's
        assert "front_eye_offset_m" not in rec["cell"] and rec["cell"]["camera_latency_steps"] >= 2
        assert sessions.describe_variant(world)["session"]["demonstrations"] is True
    for seed in (1000, 2000, 2039, 5000):                # validation, test, outside the protocol: the variant
        assert not in_demonstration_session(seed)
        assert _record(sessions, world, seed) == _record(variant, world, seed)
        assert sessions.describe_variant(world)["session"] == {
            "demonstrations": False, "between_sessions": list(sessions.between_sessions)}
    assert _record(sessions, world, 7) == _record(sessions, world, 7)              # a seed is one episode


def test_the_four_variants_on_one_day_keep_all_their_mechanisms():
    assert task_list("all-sessions") == [f"{t}_sessions" for t in ("move_pen", "open_lid", "pick_cup", "pick_sponge")]
    assert task_list("ablation") == [f"pick_cup_only_{m}" for m in ("cameras", "height", "hold", "looks", "objects")]
    for name in task_list("all-sessions"):
        task, variant = load_task(name), load_task(name.replace("_sessions", "_real"))
        assert [e.span for e in task.variation.entries] == [e.span for e in variant.variation.entries]
        assert task.cell == variant.cell and task.hold_s == variant.hold_s and task.paper == variant.paper
        assert task.between_sessions == ("cell.table_color", "cell.front_jitter", "cell.light_azimuth",
                                         "cell.light_elevation", "cell.light_ambient", "cell.light_diffuse",
                                         "cell.light_specular")              # the room, the same in all four


@pytest.mark.parametrize("text, message", [
    ('between_sessions = []\n', "between_sessions: expected a non-empty list of the file's mechanism keys, "
                                "some of: vary.object.size.0, "),
    ('between_sessions = "cell.light_azimuth"\n', "between_sessions: expected a non-empty list"),
    ('between_sessions = ["cell.light_azimuth", "cell.blur"]\n',
     "between_sessions: cell.blur not among the file's [vary] and [cell] settings; expected some of: "),
    ('between_sessions = ["hold_s"]\n', "between_sessions: hold_s not among the file's [vary] and [cell] settings"),
    ('only = ["vary.riser"]\nbetween_sessions = ["cell.light_azimuth"]\n',
     "between_sessions: cell.light_azimuth not among the file's [vary] and [cell] settings; "
     "expected some of: vary.riser"),
])
def test_bad_between_sessions_name_the_file_and_the_key(tmp_path, text, message):
    shutil.copy(TASKS_DIR / "pick_cup_real.toml", tmp_path)
    shutil.copytree(TASKS_DIR / "cells", tmp_path / "cells")
    path = tmp_path / "broken.toml"
    path.write_text('base = "pick_cup_real"\n' + text)
    with pytest.raises(WorkbenchError, match=re.escape(message)) as e:
        load_task_file(path)
    assert str(path) in str(e.value)


def test_a_derived_file_keeps_its_bases_sessions_for_what_it_keeps(tmp_path):
    base = (TASKS_DIR / "pick_cup_real.toml").read_text()
    (tmp_path / "day.toml").write_text('between_sessions = ["vary.object.color", "cell.light_azimuth"]\n' + base)
    shutil.copytree(TASKS_DIR / "cells", tmp_path / "cells")
    for only, kept in ((["vary.object.color", "vary.riser"], ("vary.object.color",)), (["vary.riser"], ())):
        (tmp_path / "part.toml").write_text(f'base = "day"\nonly = {only!r}\n'.replace("'", '"'))
        assert load_task_file(tmp_path / "part.toml").between_sessions == kept
    assert load_task_file(tmp_path / "day.toml").between_sessions == ("vary.object.color", "cell.light_azimuth")

"""Realism that changes between sessions, not between episodes: a task file's `between_sessions`.

    between_sessions = ["cell.light_azimuth", "cell.table_color", "cell.front_jitter"]

A lab records its demonstrations in one session (one afternoon: one light, one table cover, the
front camera as it was mounted that day) and evaluates its policies on other days. The
mechanisms named (in `only`'s spelling: `vary.<key>`, `cell.<setting>`, each one the file has)
keep the file's own value, the clean scene's, in every episode whose seed lies in the
demonstrations' or the probes' range (`tasks.seeds`), and are drawn per episode as usual for
every other seed: validation, test, and seeds outside the protocol. This is how Colosseum
measures its perturbations (policies trained on the default scene, evaluated under each
factor), where randomising them in the demonstrations as well would teach a policy to ignore them.
"""

from __future__ import annotations

from pathlib import Path

from ..utils.errors import WorkbenchError
from .seeds import split_of

RECORDED_IN_SESSION = ("demonstrations", "probe")      # the seed ranges recorded on the demonstrations' day


def in_demonstration_session(seed: int) -> bool:
    """Whether an episode of this seed was recorded with the demonstrations (see the module)."""
    return split_of(seed) in RECORDED_IN_SESSION


def session_keys(value, available: list[str], path: Path) -> tuple[str, ...]:
    """`between_sessions` checked against the file's own mechanisms (`derive.realism_keys`)."""
    choices = [k for k in available if k != "hold_s"]
    if not isinstance(value, list) or not value or not all(isinstance(k, str) for k in value):
        raise WorkbenchError(f"{path}: between_sessions: expected a non-empty list of the file's mechanism keys, "
                             f"some of: {', '.join(choices) or '(none: the file has no [vary] or [cell])'}; "
                             f"got {value!r}")
    unknown = [k for k in value if k not in choices]
    if unknown:
        raise WorkbenchError(f"{path}: between_sessions: {', '.join(unknown)} not among the file's [vary] and [cell] "
                             f"settings; expected some of: {', '.join(choices) or '(none)'}")
    return tuple(dict.fromkeys(value))


def without(vary: dict | None, cell: dict, keys: tuple[str, ...]) -> tuple[dict, dict]:
    """The `[vary]` and `[cell]` tables of the demonstrations' session: those without `keys`."""
    return ({k: v for k, v in (vary or {}).items() if f"vary.{k}" not in keys},
            {k: v for k, v in cell.items() if f"cell.{k}" not in keys})

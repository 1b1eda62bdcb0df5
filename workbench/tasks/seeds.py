"""The protocol's seed ranges. A seed is a placement (and everything else the task randomises), so
which range it lies in says what it may be used for:

    demonstrations   0 – 999      what policies and encoders are trained on (`collect`'s default start)
    validation    1000 – 1999     every design and tuning decision (`eval`'s default)
    test          2000 – 2999     the numbers `workbench run` reports; nothing is tuned against them
    probe         3000 – 3999     held-out demonstrations for the representation probes (`analyze`)

Anything past 3999 lies outside the protocol. Before this protocol, `eval` started at 1000 and
every choice in the README was made on seeds 1000–1019, which is why those are the validation
range now and the reported numbers come from 2000 on.
"""

from __future__ import annotations

SPLITS: dict[str, range] = {
    "demonstrations": range(0, 1000),
    "validation": range(1000, 2000),
    "test": range(2000, 3000),
    "probe": range(3000, 4000),
}
OUTSIDE = "outside the protocol"


def split_of(seed: int) -> str:
    """The range `seed` falls in, or OUTSIDE."""
    return next((name for name, r in SPLITS.items() if seed in r), OUTSIDE)


def splits_of(seeds: list[int]) -> str:
    """One name for a list of seeds: its range, or the ranges it spans joined by '+'."""
    names = list(dict.fromkeys(split_of(s) for s in seeds))
    return "+".join(names)


def describe(seeds: list[int]) -> str:
    """'seeds 2000..2099 (test range)' for messages and tables."""
    span = f"seed {seeds[0]}" if len(seeds) == 1 else f"seeds {seeds[0]}..{seeds[-1]}"
    name = splits_of(seeds)
    return f"{span} ({name}{'' if name == OUTSIDE else ' range'})"

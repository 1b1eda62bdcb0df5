"""What one `workbench run` is asked for: its conditions and settings.

Conditions are configs of the same stages, not code paths:

    condition    train --obs       sensor encoders                          pretraining run
    vision       vision            -                                        -
    none         vision+sensors    seeded random (train's --no-encoders)    -
    image        vision+sensors    pretrain/image_s<seed>                   pretrain --method image
    image-pair   vision+sensors    pretrain/image-pair_s<seed>              pretrain --method image-pair
    propra       vision+sensors    pretrain/propra_s<seed>                  pretrain --method propra
    oracle       vision+oracle     -                                        -

The oracle is not the paper's: its q_t token also carries the simulator's true object poses, an
upper bound that shows what the cameras hide (oracle >= sensors >= vision where they hide it).
`--conditions all` runs the paper's five; name `oracle` to add it.

Seeds: seed s seeds the whole row — the pretraining run whose encoders the policy fine-tunes (the
paper's three pretraining seeds pair with its three policy seeds) and the policy's weights and
batches. Shared by every row: the demonstrations (one dataset), the held-out probe demonstrations
and the evaluation placements (the same test-range seeds for every policy, so conditions are
compared pairwise on the same trials; `tasks.seeds` lists the protocol's ranges).
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path

from ..utils.errors import WorkbenchError

ORDER = ("vision", "none", "image", "image-pair", "propra")      # the paper's order, tables and plots
EXTRA = ("oracle",)                                              # ours, after the paper's
TRIALS = 100             # per policy: a 20-point paired difference (80 % vs 60 %) resolved with 80 % power
PROBE_EPISODES = 20      # held-out demonstrations the probes are fitted and scored on


@dataclass(frozen=True)
class Condition:
    obs: str                      # train --obs
    method: str | None            # the pretraining method whose encoders the policy fine-tunes
    label: str                    # as the paper's tables name it


CONDITIONS = {
    "vision": Condition("vision", None, "Vision only"),
    "none": Condition("vision+sensors", None, "None (random encoders)"),
    "image": Condition("vision+sensors", "image", "Image anchor"),
    "image-pair": Condition("vision+sensors", "image-pair", "Image anchor + pair"),
    "propra": Condition("vision+sensors", "propra", "PROPRA"),
    "oracle": Condition("vision+oracle", None, "Oracle (vision + true object poses)"),
}



def parse_conditions(text: str) -> tuple[str, ...]:
    """argparse type of --conditions: a comma-separated list of known conditions, or "all"."""
    if text.strip() == "all":
        return ORDER
    names = [n.strip() for n in text.split(",") if n.strip()]
    unknown = [n for n in names if n not in CONDITIONS]
    if unknown or not names:
        what = f"unknown condition {unknown[0]!r}" if unknown else "no condition given"
        raise argparse.ArgumentTypeError(f"{what}; expected all or a comma-separated list of: "
                                         f"{', '.join(ORDER + EXTRA)}")
    return tuple(dict.fromkeys(names))


@dataclass
class RunConfig:
    task: str
    out: Path
    preset: str = "quick"
    conditions: tuple[str, ...] = ("propra",)
    seeds: int = 1                          # seeds 0 .. seeds-1
    trials: int = TRIALS                    # test-range rollouts per policy
    validation_trials: int = 0              # validation-range rollouts per policy (not in the tables)
    probe_episodes: int = PROBE_EPISODES    # held-out demonstrations (probe range) for `analyze`
    image_weights: Path | None = None       # ImageNet ResNet-18 weights for the image anchors (None: random)
    data: Path | None = None                # None: collect `episodes` scripted demonstrations into out/data
    episodes: int | None = None             # when collecting (default 50)
    image_size: int | None = None           # when collecting (default 96 for quick, 224 for paper)
    epochs: int | None = None               # policy epochs (default: the preset's)
    pretrain_epochs: int | None = None      # pretraining epochs, every method (default: the preset's)
    random_shift: int | None = None         # the policy images' training shift, px (default: the preset's)
    anchor: str = "absolute"                # PROPRA's anchor h_t: the paper's, or "relative" (learn.samples)
    max_steps: int | None = None            # cap on each rollout (default: the task's time limit)
    workers: int = 2                        # collection and evaluation processes
    rerun: bool = False
    rerun_save: Path | None = None
    progress: bool = True
    ray: str | None = None                  # the stages are Ray tasks (`raystages`); "" Ray's default address

    def __post_init__(self):
        self.out = Path(self.out)
        unknown = [c for c in self.conditions if c not in CONDITIONS]
        if unknown:
            raise WorkbenchError(f"--conditions: unknown condition {unknown[0]!r}; expected a comma-separated list "
                                 f"of: {', '.join(ORDER + EXTRA)}")
        if self.seeds < 1:
            raise WorkbenchError(f"--seeds must be at least 1, got {self.seeds}")
        if self.data is not None and (self.episodes is not None or self.image_size is not None):
            flag = "--episodes" if self.episodes is not None else "--image-size"
            raise WorkbenchError(f"{flag} applies when `workbench run` collects the demonstrations; "
                                 f"--data {self.data} is used as it is")
        if self.anchor != "absolute" and "propra" not in self.conditions:
            raise WorkbenchError(f"--anchor {self.anchor} applies to PROPRA's pretraining; --conditions has no propra")
        if self.ray is not None and (self.rerun or self.rerun_save):
            raise WorkbenchError("--ray and --rerun/--rerun-save exclude each other: the stages run in Ray's "
                                 "workers, which log nowhere")

    def label(self, condition: str) -> str:
        """The table row's name; an image anchor's says how its ResNet-18 started."""
        text = CONDITIONS[condition].label
        if CONDITIONS[condition].method in ("image", "image-pair"):
            text += " (ImageNet init)" if self.image_weights else " (random init)"
        if CONDITIONS[condition].method == "propra" and self.anchor != "absolute":
            text += f" ({self.anchor} anchor)"
        return text

    @property
    def seed_list(self) -> list[int]:
        return list(range(self.seeds))

    @property
    def ordered(self) -> list[str]:
        return [c for c in ORDER + EXTRA if c in self.conditions]

    @property
    def methods(self) -> list[str]:
        return [CONDITIONS[c].method for c in self.ordered if CONDITIONS[c].method]


class RunInterrupted(KeyboardInterrupt):
    """Ctrl-C (or a stage's own interruption) during `stage`; finished stages are kept."""

    def __init__(self, stage: str):
        super().__init__(stage)
        self.stage = stage


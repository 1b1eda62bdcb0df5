"""The paper's numbers (real robot, 3 seeds x 20 trials; Tables I-III), printed beside ours for scale."""

from functools import lru_cache

from ..tasks import load_task
from ..utils.errors import WorkbenchError

PAPER_TASKS = {"pick_cup": "PickCup", "pick_sponge": "PickSponge", "move_pen": "MovePen", "open_lid": "OpenLid"}
PAPER_SUCCESS = {        # [%] mean, SD over seeds
    "pick_cup": {"vision": (11.7, 7.6), "none": (61.7, 5.8), "image": (75.0, 13.2), "image-pair": (76.7, 7.6),
                 "propra": (81.7, 5.8)},
    "pick_sponge": {"vision": (35.0, 5.0), "none": (51.7, 12.6), "image": (75.0, 13.2), "image-pair": (71.7, 2.9),
                    "propra": (81.7, 7.6)},
    "move_pen": {"vision": (31.7, 10.4), "none": (20.0, 8.7), "image": (60.0, 14.1), "image-pair": (63.3, 2.9),
                 "propra": (63.3, 5.8)},
    "open_lid": {"vision": (43.3, 7.6), "none": (28.3, 15.3), "image": (76.7, 12.6), "image-pair": (76.7, 7.6),
                 "propra": (73.3, 5.8)},
}
PAPER_SUCCESS_AVG = {"vision": 30.4, "none": 40.4, "image": 71.7, "image-pair": 72.1, "propra": 75.0}
PAPER_TTC = {            # R² of the time to contact from the frozen proximity embedding, mean, SD
    "pick_cup": {"propra": (0.694, 0.002), "image": (0.675, 0.011), "image-pair": (0.664, 0.005),
                 "untrained": (0.535, 0.010), "raw": (0.511, None)},
    "pick_sponge": {"propra": (0.440, 0.015), "image": (0.377, 0.034), "image-pair": (0.372, 0.035),
                    "untrained": (0.145, 0.016), "raw": (0.327, None)},
    "move_pen": {"propra": (0.544, 0.008), "image": (0.545, 0.010), "image-pair": (0.554, 0.007),
                 "untrained": (0.500, 0.015), "raw": (0.347, None)},
    "open_lid": {"propra": (0.680, 0.026), "image": (0.652, 0.006), "image-pair": (0.643, 0.005),
                 "untrained": (0.622, 0.009), "raw": (0.400, None)},
}


@lru_cache(maxsize=None)
def paper_task(task: str) -> str:
    """The paper's task that `task` stands for: its file's `paper` key (a realistic variant's, or
    an ablation's through its base), else its own name (also when the file is gone); read once per
    process, as a report asks for it per table cell."""
    try:
        return load_task(task).paper or task
    except WorkbenchError:
        return task

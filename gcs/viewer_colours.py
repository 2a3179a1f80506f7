"""The viewer's colours: an ally's by who flies it (AI, expert, operator; lost grey), a track's by its payload."""

from __future__ import annotations

import numpy as np

BLUE = (0.15, 0.45, 1.0)  # an ally flown by the AI (or by nobody: "-")
EXPERT = (0.0, 0.85, 0.95)  # an ally flown by the expert (pseudo-human: heuristic or checkpoint)
OPERATOR = (1.0, 0.15, 0.85)  # an ally the operator has taken over
LOST = (0.45, 0.45, 0.5)
WHITE = (1.0, 1.0, 1.0)
RED = (0.9, 0.1, 0.1)
ASSIGN = (1.0, 0.85, 0.1)
TRAIL = (0.45, 0.7, 1.0)
TRUTH_TRAIL = (0.85, 0.35, 0.35)
PAYLOAD_RGB = np.array(
    [
        (1.0, 1.0, 1.0),  # -1: not identified
        (0.1, 0.85, 0.2),  # 0 safe
        (0.6, 0.6, 0.6),  # 1 unknown
        (1.0, 0.55, 0.0),  # 2 moderate
        (0.95, 0.1, 0.1),  # 3 dangerous
    ]
)
CONTROLLERS = ("ai", "expert", "operator", "-")  # Scene.ally_controller's values ("none" reads as "-")
CONTROLLER_RGB = np.array([BLUE, EXPERT, OPERATOR, BLUE])
CONTROLLER_INDEX = {"ai": 0, "expert": 1, "operator": 2, "-": 3, "none": 3, "": 3}
CONTROLLER_SUFFIX = ("", " ex", " op", "")  # after "D3" in the label: the controller by more than colour

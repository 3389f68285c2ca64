"""The names the studies read in a run: the scenarios' instance names (ssp/make_scenarios.py
writes the same) and the variables of the project's FMUs that the metrics use."""
from __future__ import annotations

PLANT, TARGET, TRACKER, LQR = "plant", "target", "tracker", "lqr"

#: the tracker's tracking error e[1..3]: position (m) and orientation (rad), Eq. (36), as the
#: tracker measures it (the target's measurement noise included)
ERROR_COLUMNS = tuple(f"{TRACKER}.e[{i}]" for i in (1, 2, 3))
#: the target's true pose (no measurement noise) and the plant's end-effector pose y_e
#: (m, m, rad): their difference is the true tracking error, on which docking is judged
TRUE_POSE_COLUMNS = tuple(f"{TARGET}.yt_true[{i}]" for i in (1, 2, 3))
END_EFFECTOR_COLUMNS = tuple(f"{PLANT}.ye[{i}]" for i in (1, 2, 3))
#: the plant's tip deflections u_1(L1), u_2(L2) (m)
TIP_COLUMNS = tuple(f"{PLANT}.u_tip[{i}]" for i in (1, 2))
#: the controllers' commands: the tracker's rigid-body forces F and the LQR's moments tau
COMMAND_PREFIXES = (f"{TRACKER}.F[", f"{LQR}.tau[")
#: the FMI log category under which the plant reports a state that stopped being finite
DIVERGENCE_CATEGORY = "divergence"

"""The tasks an agent asks the supervisor about: the names a `help.request` carries in
`task` (recorded, so a name never changes), and what more than one part of the system
must know of each task.

| task | asked by | about | an edit answers with |
|---|---|---|---|
| `merge_approval` | a puzzle solver | may these two clusters merge | where the piece goes |
| `trim_approval` | a puzzle solver | is this the puzzle's frame | the frame |
| `pose_estimation` | the robot | is my pose estimate right | the pose |
| `hmd_relocalize` | the AR headset | where am I | the pose |
| `map_area` | the robot | map this area for me (the headset walks it) | (no edit) |
"""

from __future__ import annotations

MERGE_APPROVAL = "merge_approval"
TRIM_APPROVAL = "trim_approval"
POSE_ESTIMATION = "pose_estimation"
HMD_RELOCALIZE = "hmd_relocalize"
MAP_AREA = "map_area"

SLAM_TASKS = (POSE_ESTIMATION, HMD_RELOCALIZE, MAP_AREA)
#: The tasks an edit answers with a pose.
POSE_TASKS = (POSE_ESTIMATION, HMD_RELOCALIZE)
#: The tasks a supervisor may answer with an edit.
EDIT_TASKS = (MERGE_APPROVAL, TRIM_APPROVAL, POSE_ESTIMATION, HMD_RELOCALIZE)
#: Tasks whose decline keeps what the agent would have done alone: the robot's pose
#: request goes on with its own estimate on an approval and on a decline alike; only an
#: edit (a pose) changes it.
DECLINE_KEEPS = frozenset({POSE_ESTIMATION})

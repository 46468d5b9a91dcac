"""Physical constants of the workcell that more than one stage needs, each stated once.

Settings a user may change live in :mod:`actnerf_lite.configs`; these are facts of the robot
and the scene.
"""
from __future__ import annotations

#: The Panda's gripper: the fingers open 4 cm each, 8 cm between the pads.
MAX_OPENING_M = 0.08
#: How deep the pad centre sits inside the object's near face in the default grasp.
PAD_DEPTH_M = 0.025
#: Lowest pad centre above the table: the hand is about +-3.2 cm thick, and lower forward
#: grasps put link5/link6 on the table.
MIN_GRASP_HEIGHT_M = 0.05
#: Vertical field of view of every camera: the arms' wrist cameras, the ground-truth renders and
#: the learner's intrinsics.
CAMERA_FOVY_DEG = 45.0
#: Height of the table top above the floor (world z): the object rests on it, the arms stand on it.
TABLE_TOP_Z = 0.40

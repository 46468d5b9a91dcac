"""The dual-Franka workcell in MuJoCo (paper V-A): the scene, inverse kinematics, motion and paths,
the reach map, captures, and the Move / Flip / Lift primitives behind a thin ``Workcell``."""

"""What the robot perceives with the model (paper IV-C, IV-D): segmentation into object /
background / unknown pixels, grasp candidates and their score G_s (eq. 9), and re-acquiring the
object's pose after a flip (iNeRF) or a lost pose (resting-pose search).

Knows the NeRF and the objects, not the simulator: a grasp here is a pose in the object frame."""

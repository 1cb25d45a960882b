"""The hand model: the validated hand description, forward kinematics, URDF/MJCF export."""

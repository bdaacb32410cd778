"""The simulated cell: UR5 and gripper assets, table objects, RGB-D camera, simulated operator."""

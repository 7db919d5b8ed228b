"""What the robot and the laptop share: the design schema, the leg layout and the pure gait math.

Nothing here imports numpy, torch or mujoco: the robot's runtime depends on it.
"""

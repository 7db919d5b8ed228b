"""The robot runtime: the fixed-rate control loop, its modes, gait switching, safety and status."""

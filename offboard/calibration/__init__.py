"""Calibration of the simulator from the robot's own logs (issue 13 #2).

``segments`` cuts logged walks out of telemetry logs, ``replay`` walks each one again through the
same controller in MuJoCo and scores the difference, ``fit`` minimises it over the uncertain
constants (``offboard.sim.materials.SimParameters``), ``file`` reads and writes ``calibration.json``,
``report`` prints and plots the fit.
"""

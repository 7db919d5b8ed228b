"""Calibration of the simulator from the robot's own logs (issue 13 #2).

``segments`` cuts logged walks out of telemetry logs (and reads every tick as arrays),
``closed_form`` scores the motor's own equations on the logged ticks (no simulation), ``replay``
walks each logged walk again through the same controller in MuJoCo and scores its steady-walking
averages, ``fit`` minimises both over the uncertain constants
(``offboard.sim.materials.SimParameters``) and says what the logs cannot identify, ``file`` reads
and writes ``calibration.json``, ``report`` prints and plots the fit.
"""

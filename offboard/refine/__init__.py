"""Gait refinement on the robot (issue 13 #4): robot trials with the simulation as prior knowledge.

``distance`` runs the command that measures how far a trial went (a tape-measure prompt, a tracker
query, the twin's ``rhex-hil twin-distance``); ``robot`` runs one measured trial through the
runtime's own power path; ``model`` is the surrogate (the simulator's prediction as the prior mean,
a GP on the robot-minus-simulator residual) and its proposals; ``run`` is the resumable loop with
its log, report and figure.
"""

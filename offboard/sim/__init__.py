"""The MiniRHex in MuJoCo: compliant whegs, XL-320 motors, four terrains, 10 s trials scored as the paper does.

``materials`` holds every physical constant; ``wheg`` the beam model and per-joint stiffness;
``model`` builds the MJCF; ``terrains`` reads the terrain data files; ``plant`` is the simulated
robot driven by servo-frame output ratios; ``trial`` runs the shared controller against the plant
(``evaluate``); ``scoring`` turns poses and energies into the paper's metrics.
"""

"""The MiniRHex in MuJoCo: compliant whegs, XL-320 motors, terrains, 10 s trials scored as the paper does.

``materials`` holds every physical constant (and ``SimParameters``, the uncertain ones as one
overridable set); ``wheg`` the beam model and per-joint stiffness; ``model`` builds the MJCF;
``terrain_file`` reads and validates terrain files (the built-in four and the user's) and
``terrains`` turns them into MJCF; ``plant`` is the simulated robot driven by servo-frame output
ratios; ``trial`` runs the shared controller against the plant (``evaluate``); ``scoring`` turns
poses and energies into the paper's metrics.
"""

"""The laptop side of the co-design: MuJoCo model and terrains, trials, optimiser, exports, push."""

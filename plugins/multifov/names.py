"""Names the multi-FOV plugin declares to its hooks and its modules share.

Here, not in the package's hook module, so that a module the hooks load on use can import them without
importing that hook module back; and light (no numpy), so the CLI registers the hooks fast.
"""
DATASET_FORMAT = "multifov-dataset/1"
BUDGET_QUANTITIES = ("turntable_angle", "turntable_wobble", "star_direction")  # Type B inputs of .budget
LOSSES = ("linear", "soft_l1", "huber", "cauchy", "arctan")  # scipy.optimize.least_squares' losses (stage 2)

"""Names the IMU plugin declares to its hooks and its modules share.

Here, not in the package's hook module, so that a module the hooks load on use can import them without
importing that hook module back; and light (no numpy), so the CLI registers the data handlers fast.
"""
DATASET_FORMAT = "imu-dataset/1"
RUNLOG_FORMAT = "runlog:imu"  # run logs of stands with a device of kind imu (metrostand.formats)
BUDGET_QUANTITIES = ("gravity", "rate_scale", "turntable_angle", "turntable_wobble", "turntable_levelling",
                     "turn_angle")  # Type B inputs of .budget (the last four: .table_inputs)
DESIGNS = ("positions24_rates", "positions24", "faces6_rates", "faces6", "single")  # of .simulate, here for the CLI

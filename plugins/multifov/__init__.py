"""The multi-FOV star sensor plugin: model, data sets, calibration (conventions.md)."""

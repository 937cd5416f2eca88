"""Discrepancy diagnosis of multi-FOV calibration data (issue 5): ``metrostand diagnose``, the
``multifov_diagnosis`` analysis, residual-structure tests, model selection over the effects catalogue,
observability of the effects the track cannot see, report plots."""

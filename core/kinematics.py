"""Rotary axis kinematics shared by the simulated stage and the turntable emulators.

One axis moves on a trapezoidal (or triangular) velocity profile limited by ``max_rate_deg_s`` and
``max_accel_deg_s2``, then needs ``settle_s`` before it counts as at rest; the reported angle is the
true angle quantised to the encoder resolution. Times are seconds of whatever clock drives the axis.
"""
from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass
class AxisKinematics:
    max_rate_deg_s: float = 20.0
    max_accel_deg_s2: float = 50.0
    settle_s: float = 0.2
    encoder_resolution_deg: float = 1e-5
    position_deg: float = 0.0  # true angle at rest or at the start of the current move

    def __post_init__(self) -> None:
        self._start = self.position_deg
        self._target = self.position_deg
        self._t0 = 0.0
        self._duration = 0.0
        self._stuck = False

    # -- commands --------------------------------------------------------------------------------
    def command(self, target_deg: float, now: float) -> float:
        """Start a move to ``target_deg`` at time ``now``; returns the time at which it will be settled."""
        self._start = self.true_position(now)
        self._target = float(target_deg)
        self._t0 = now
        self._duration = self.move_time(abs(self._target - self._start))
        return self.settled_at()

    def stop(self, now: float) -> None:
        """Stop where the axis is now (an ideal stop; the deceleration ramp is not modelled)."""
        here = self.true_position(now)
        self._start = self._target = here
        self._t0 = now
        self._duration = 0.0

    def set_stuck(self, stuck: bool, now: float) -> None:
        """Fault injection: a stuck axis holds its present angle and ignores further motion."""
        self.stop(now)
        self._stuck = stuck

    # -- state -----------------------------------------------------------------------------------
    @property
    def target_deg(self) -> float:
        return self._target

    def move_time(self, distance_deg: float) -> float:
        """Duration (s) of a move of ``distance_deg`` from rest to rest, settle excluded."""
        v, a = self.max_rate_deg_s, self.max_accel_deg_s2
        d_ramp = v * v / a  # distance used by accelerating plus decelerating to/from full rate
        if distance_deg <= d_ramp:
            return 2.0 * math.sqrt(distance_deg / a)
        return 2.0 * v / a + (distance_deg - d_ramp) / v

    def settled_at(self) -> float:
        return self._t0 + self._duration + (self.settle_s if self._duration > 0 else 0.0)

    def true_position(self, now: float) -> float:
        """True angle (deg) at time ``now``."""
        if self._stuck:
            return self._start
        tau = now - self._t0
        if tau >= self._duration or self._duration == 0.0:
            return self._target
        if tau <= 0:
            return self._start
        d = self._target - self._start
        dist, sign = abs(d), math.copysign(1.0, d)
        v, a = self.max_rate_deg_s, self.max_accel_deg_s2
        t_acc = min(v / a, self._duration / 2.0)
        v_peak = a * t_acc
        if tau < t_acc:
            s = 0.5 * a * tau * tau
        elif tau < self._duration - t_acc:
            s = 0.5 * a * t_acc * t_acc + v_peak * (tau - t_acc)
        else:
            rem = self._duration - tau
            s = dist - 0.5 * a * rem * rem
        return self._start + sign * s

    def reported_position(self, now: float) -> float:
        """Encoder reading (deg): the true angle quantised to the encoder resolution."""
        q = self.encoder_resolution_deg
        p = self.true_position(now)
        return round(p / q) * q if q > 0 else p

    def moving(self, now: float) -> bool:
        return not self._stuck and now < self._t0 + self._duration

    def at_rest(self, now: float) -> bool:
        return not self.moving(now) and now >= self.settled_at()

    def on_target(self, now: float, tolerance_deg: float) -> bool:
        return self.at_rest(now) and abs(self.true_position(now) - self._target) <= tolerance_deg

"""The test vendor plugin's turntable (``turntable/acme`` of the ``metrostand-acme`` fixture package) runs the conformance kit.

ACME's table is simulated by the vendor's package and has no emulator and no fault injection, so only
the fault-independent part of the kit runs here (identify, limits, move and query, on-target, stop
mid-move); every fault test is skipped by the kit itself (``Rig.supports`` is empty).
"""
import pytest

from metrostand.conformance import Rig, TurntableConformance, recording_context
from metrostand.registry import default_registry


class NoFaults:
    """ACME's table cannot inject faults (the kit skips every fault test before calling this)."""

    def inject(self, kind, count=1, after=0, **params):
        raise NotImplementedError(f"turntable/acme cannot inject {kind!r}")

    def clear(self, kind=None):
        pass


class TestAcmeConformance(TurntableConformance):
    @pytest.fixture
    def rig(self):
        ctx, events = recording_context("acme_table")  # on wall time, so that moves take real time
        stage = default_registry().device_kind("turntable", "acme").factory({"model": "AT-500", "range_deg": 120.0}, ctx)
        yield Rig(stage, NoFaults(), events, supports=frozenset(), move_timeout_s=15.0)
        stage.close()

"""Test-session settings.

pytest-xdist runs one worker per core; OpenBLAS would start its own thread per core in each worker and
its spinning threads then fight over the two cores (the sky diagnosis fixture took 169 s in the suite
against 10 s alone). One BLAS thread per worker process; set before numpy is first imported.
"""
from metrostand.parallel import one_blas_thread_by_default

one_blas_thread_by_default()


import pytest  # noqa: E402  (after the thread settings above)


@pytest.fixture
def fsyncs(monkeypatch) -> list:
    """The file descriptors the run log fsyncs during the test, in order (the real fsync still runs)."""
    import metrostand.runlog as runlog_mod

    calls, real = [], runlog_mod.os.fsync
    monkeypatch.setattr(runlog_mod.os, "fsync", lambda fd: (calls.append(fd), real(fd))[1])
    return calls

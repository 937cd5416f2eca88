"""The archive's tables (SQLAlchemy 2 declarative): sensors, runs (with the other paths of their logs), calibrations
with their results, certificates, verdicts.

Times are UTC. Hashes are SHA-256 hex digests of the file's bytes (``runs.sha256``, ``certificates.sha256``)
or, for a calibration, of its document in canonical JSON (sorted keys), so that the same result registered
from its run log and from its JSON file is one calibration. The schema is created and moved on by the
Alembic migrations in ``migrations/`` (applied on open, :func:`metrostand.plugins.archive.db.open_archive`).
"""
from __future__ import annotations

from datetime import datetime

from sqlalchemy import DateTime, Float, ForeignKey, Integer, String, Text, UniqueConstraint
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column, relationship


class Base(DeclarativeBase):
    pass


class Sensor(Base):
    """An item calibrated on a stand: its device type (the stand file's ``kind``) and serial, as the device reported it."""

    __tablename__ = "sensors"
    __table_args__ = (UniqueConstraint("type", "serial"),)
    id: Mapped[int] = mapped_column(primary_key=True)
    type: Mapped[str] = mapped_column(String(100))
    serial: Mapped[str] = mapped_column(String(200), index=True)
    vendor: Mapped[str | None] = mapped_column(String(200))
    model: Mapped[str | None] = mapped_column(String(200))
    runs: Mapped[list[Run]] = relationship(back_populates="sensor")
    calibrations: Mapped[list[Calibration]] = relationship(back_populates="sensor")


class Run(Base):
    """A run log: where it is, its hash when registered, and what its header says. A run is its SHA-256: the same
    bytes under another path are a copy of the run (:class:`RunCopy`), not another run."""

    __tablename__ = "runs"
    id: Mapped[int] = mapped_column(primary_key=True)
    sensor_id: Mapped[int | None] = mapped_column(ForeignKey("sensors.id"))
    log_path: Mapped[str] = mapped_column(Text, unique=True)
    sha256: Mapped[str | None] = mapped_column(String(64))
    size_bytes: Mapped[int | None] = mapped_column(Integer)
    stand: Mapped[str | None] = mapped_column(String(200))
    procedure: Mapped[str | None] = mapped_column(String(200))
    operator: Mapped[str | None] = mapped_column(String(200))
    started_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True))
    ended_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True))
    status: Mapped[str] = mapped_column(String(40))  # running, completed, aborted, fault, interrupted
    points: Mapped[int | None] = mapped_column(Integer)
    registered_at: Mapped[datetime] = mapped_column(DateTime(timezone=True))
    sensor: Mapped[Sensor | None] = relationship(back_populates="runs")
    calibrations: Mapped[list[Calibration]] = relationship(back_populates="run")
    verdicts: Mapped[list[Verdict]] = relationship(back_populates="run", cascade="all, delete-orphan")
    copies: Mapped[list[RunCopy]] = relationship(back_populates="run", cascade="all, delete-orphan", order_by="RunCopy.id")


class RunCopy(Base):
    """Another path of a registered run's log: a file with the run's SHA-256 (a copy), registered after the run."""

    __tablename__ = "run_copies"
    id: Mapped[int] = mapped_column(primary_key=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id"))
    path: Mapped[str] = mapped_column(Text, unique=True)
    registered_at: Mapped[datetime] = mapped_column(DateTime(timezone=True))
    run: Mapped[Run] = relationship(back_populates="copies")


class Calibration(Base):
    """A calibration document (``multifov-calibration/1``, ``imu-calibration/1``), from a run log or a JSON file."""

    __tablename__ = "calibrations"
    id: Mapped[int] = mapped_column(primary_key=True)
    sensor_id: Mapped[int | None] = mapped_column(ForeignKey("sensors.id"))
    run_id: Mapped[int | None] = mapped_column(ForeignKey("runs.id"))
    format: Mapped[str] = mapped_column(String(100))
    doc_sha256: Mapped[str] = mapped_column(String(64), unique=True)
    source: Mapped[str] = mapped_column(Text)  # the JSON file, or RUN.mcap#/analysis/<name>
    budget_source: Mapped[str | None] = mapped_column(Text)  # the metrostand-budget/1 file that gave u, U, k
    budget_sha256: Mapped[str | None] = mapped_column(String(64))
    suspect: Mapped[str | None] = mapped_column(Text)  # what its own checks reject (None: they pass, or it has none)
    data_path: Mapped[str | None] = mapped_column(Text)  # a data set's descriptor (a budget of a data set)
    data_files: Mapped[str | None] = mapped_column(Text)  # JSON list: its manifest's names (docs/archive.md)
    data_sha256: Mapped[str | None] = mapped_column(String(64))  # the SHA-256 of its manifest
    calibrated_at: Mapped[datetime] = mapped_column(DateTime(timezone=True))
    registered_at: Mapped[datetime] = mapped_column(DateTime(timezone=True))
    sensor: Mapped[Sensor | None] = relationship(back_populates="calibrations")
    run: Mapped[Run | None] = relationship(back_populates="calibrations")
    results: Mapped[list[Result]] = relationship(back_populates="calibration", cascade="all, delete-orphan")
    certificates: Mapped[list[Certificate]] = relationship(back_populates="calibration")


class Result(Base):
    """One reported quantity of a calibration: value, the fit's σ (Type A), the combined standard uncertainty
    ``u`` and, where the document has a budget, the expanded uncertainty ``U`` with its coverage factor ``k``."""

    __tablename__ = "results"
    __table_args__ = (UniqueConstraint("calibration_id", "parameter"),)
    id: Mapped[int] = mapped_column(primary_key=True)
    calibration_id: Mapped[int] = mapped_column(ForeignKey("calibrations.id"))
    parameter: Mapped[str] = mapped_column(String(200))
    unit: Mapped[str | None] = mapped_column(String(40))
    value: Mapped[float] = mapped_column(Float)
    sigma: Mapped[float | None] = mapped_column(Float)
    u: Mapped[float | None] = mapped_column(Float)
    u_source: Mapped[str] = mapped_column(String(40))  # "budget" or "sigma" (no budget: the fit's σ stands in)
    expanded: Mapped[float | None] = mapped_column(Float)
    k: Mapped[float | None] = mapped_column(Float)
    calibration: Mapped[Calibration] = relationship(back_populates="results")


class Certificate(Base):
    """A certificate file (PDF, HTML) with its hash, bound to the calibration or run it certifies."""

    __tablename__ = "certificates"
    id: Mapped[int] = mapped_column(primary_key=True)
    calibration_id: Mapped[int | None] = mapped_column(ForeignKey("calibrations.id"))
    run_id: Mapped[int | None] = mapped_column(ForeignKey("runs.id"))
    path: Mapped[str] = mapped_column(Text, unique=True)
    sha256: Mapped[str] = mapped_column(String(64))
    media_type: Mapped[str] = mapped_column(String(100))
    registered_at: Mapped[datetime] = mapped_column(DateTime(timezone=True))
    calibration: Mapped[Calibration | None] = relationship(back_populates="certificates")


class Verdict(Base):
    """A verdict a run log records (pass/fail of a check), as that log states it."""

    __tablename__ = "verdicts"
    id: Mapped[int] = mapped_column(primary_key=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id"))
    name: Mapped[str] = mapped_column(String(200))
    outcome: Mapped[str] = mapped_column(String(40))
    detail: Mapped[str | None] = mapped_column(Text)  # JSON
    run: Mapped[Run] = relationship(back_populates="verdicts")

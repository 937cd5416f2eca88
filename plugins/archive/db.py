"""Opening an archive by URL: SQLite file by default, PostgreSQL for a lab-wide one; migrations applied on open.

``--db`` takes a SQLAlchemy URL (``sqlite:///runs/archive.sqlite``, ``postgresql://user@host:5432/lab``;
a ``postgresql://`` URL without a driver uses psycopg 3) or a plain file path (an SQLite file). Default:
``$METROSTAND_ARCHIVE`` or ``runs/archive.sqlite``. Opening applies the migrations shipped in
``migrations/`` up to the newest (Alembic), so an older archive is brought forward on first use;
``read_only`` opens without migrating and refuses writes (``archive serve``).
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from metrostand.errors import UserError

DEFAULT_PATH = Path("runs") / "archive.sqlite"
MIGRATIONS = Path(__file__).resolve().parent / "migrations"


def resolve_url(db: str | None) -> str:
    """The SQLAlchemy URL of ``db`` (a URL or an SQLite file path; None: the default archive)."""
    db = db or os.environ.get("METROSTAND_ARCHIVE") or str(DEFAULT_PATH)
    if "://" not in db:
        return f"sqlite:///{Path(db).absolute()}"
    scheme, _, rest = db.partition("://")
    if scheme in ("postgresql", "postgres"):
        return f"postgresql+psycopg://{rest}"
    return db


@dataclass
class Archive:
    """An open archive: ``engine``, ``session()`` (a context-managed ORM session) and its ``url`` (password hidden)."""

    engine: object
    url: str

    def session(self):  # noqa: ANN201 - sqlalchemy.orm.Session
        from sqlalchemy.orm import Session

        return Session(self.engine, expire_on_commit=False)

    def close(self) -> None:
        """Close the engine's pooled connections (``Engine.dispose``); a later ``session()`` connects again."""
        self.engine.dispose()


def open_archive(db: str | None = None, *, read_only: bool = False, create: bool = True) -> Archive:
    """Open and migrate the archive at ``db``; ``create``: make a missing SQLite file (and its folder), else (the
    read commands, and always with ``read_only``) a missing SQLite file is a UserError."""
    from sqlalchemy import create_engine, event
    from sqlalchemy.engine import make_url
    from sqlalchemy.exc import ArgumentError, DBAPIError, NoSuchModuleError, SQLAlchemyError

    text = resolve_url(db)
    hint = "give an SQLite file or a URL such as sqlite:///runs/archive.sqlite or postgresql://user@host/db"
    try:
        url = make_url(text)
        if url.get_backend_name() == "sqlite" and url.database and url.database != ":memory:":
            if (read_only or not create) and not Path(url.database).is_file():
                raise UserError("no archive at this path", file=url.database,
                                hint="create it with `metrostand archive add FILE... --db PATH` (or `metrostand run ... "
                                     "--archive PATH`), or check the path")
            Path(url.database).parent.mkdir(parents=True, exist_ok=True)
        engine = create_engine(url)
    except (ArgumentError, NoSuchModuleError, ValueError) as exc:
        raise UserError(f"{db!r} is not a database URL ({exc})", hint=hint) from None
    shown = url.render_as_string(hide_password=True)
    if url.get_backend_name() == "sqlite":
        event.listen(engine, "connect", _sqlite_pragmas(read_only))
    elif read_only:
        event.listen(engine, "connect", _postgresql_read_only)
    try:
        with engine.begin() as conn:
            if read_only:
                _check_current(conn, shown)
            else:
                _migrate(conn)
    except DBAPIError as exc:
        engine.dispose()
        raise refused(shown, exc) from None
    except SQLAlchemyError as exc:
        engine.dispose()
        raise UserError(f"cannot open the archive {shown}: {type(exc).__name__}: {str(exc).splitlines()[0]}", hint=hint) from None
    return Archive(engine, shown)


def refused(shown: str, exc: Any) -> UserError:
    """The server or file refusing (unreachable, no such database, not a database file), a DBAPIError, as the
    UserError that names the archive ``shown``."""
    first = (str(exc.orig).strip().splitlines() or [type(exc.orig).__name__])[0]
    return UserError(f"cannot open the archive {shown}: {first}",
                     hint="check the URL (user, host, port, database) and that its server runs, or the SQLite file")


def alembic_config(conn):  # noqa: ANN001, ANN201 - an alembic Config
    """The Alembic configuration of the archive's migrations, bound to the SQLAlchemy connection ``conn`` (for
    ``alembic.command``: bring an archive to a given migration, say which one it is at)."""
    from alembic.config import Config

    cfg = Config()
    cfg.set_main_option("script_location", str(MIGRATIONS))
    cfg.attributes["connection"] = conn
    return cfg


def _migrate(conn) -> None:  # noqa: ANN001
    from alembic import command

    command.upgrade(alembic_config(conn), "head")


def _check_current(conn, shown: str) -> None:  # noqa: ANN001
    """A read-only open needs an archive at the newest migration (nothing may be written to bring it there)."""
    from alembic.runtime.migration import MigrationContext
    from alembic.script import ScriptDirectory

    head = ScriptDirectory.from_config(alembic_config(conn)).get_current_head()
    current = MigrationContext.configure(conn).get_current_revision()
    if current != head:
        raise UserError(f"the archive {shown} is at migration {current or 'none'}, this metrostand needs {head}",
                        hint="open it once for writing (metrostand archive list) to migrate it")


def _sqlite_pragmas(read_only: bool):  # noqa: ANN202
    def on_connect(dbapi_conn, _record) -> None:  # noqa: ANN001
        cur = dbapi_conn.cursor()
        cur.execute("PRAGMA foreign_keys=ON")
        if read_only:
            cur.execute("PRAGMA query_only=ON")
        cur.close()

    return on_connect


def _postgresql_read_only(dbapi_conn, _record) -> None:  # noqa: ANN001
    cur = dbapi_conn.cursor()
    cur.execute("SET SESSION CHARACTERISTICS AS TRANSACTION READ ONLY")
    cur.close()
    dbapi_conn.commit()

"""``metrostand run ... --archive URL``: the run is registered when its log has its header (status ``running``)
and brought up to date when it ends (status, end time, points, hash, the calibrations its analyses wrote)."""
from __future__ import annotations

from pathlib import Path

from metrostand.hooks import RunOption

from .db import Archive, open_archive, refused  # light: SQLAlchemy loads on opening


def _register(archive: Archive, log: Path, status: str | None) -> None:
    """Register or update the run; the archive keeps no connection open while the run goes on (a server may close
    an idle one), and one refusing it now (gone, no longer a database) is a UserError as on opening."""
    from sqlalchemy.exc import DBAPIError

    from .ingest import register_run

    try:
        with archive.session() as s, s.begin():
            register_run(s, log, status=status, update=True)
    except DBAPIError as exc:
        raise refused(archive.url, exc) from None
    finally:
        archive.close()


RUN_OPTION = RunOption("archive", "register the run in this archive as it runs (SQLite file or URL, see `metrostand archive`)",
                       "URL", open_archive, lambda archive, log: _register(archive, log, "running"),
                       lambda archive, log: _register(archive, log, None), Archive.close)

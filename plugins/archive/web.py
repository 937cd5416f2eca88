"""``metrostand archive serve``: the archive as a read-only web page on localhost (Starlette, served by uvicorn).

Pages: ``/`` (sensors, runs), ``/sensors/{id}`` (calibrations with their certificates, a suspect one marked
SUSPECT with its statement as ``history`` prints it, each parameter's
history: value ± u per calibration, change in units of the combined uncertainty, flags beyond k = 2),
``/sensors/{id}/parameters/{name}`` (one parameter's history with its trend plot, an SVG drawn on request
by matplotlib: ``/sensors/{id}/plots/{name}.svg``), ``/runs/{id}``, ``/certificates/{id}`` (the file,
refused with 409 when it changed since it was registered). Only GET (and HEAD) is answered; the database
is opened read-only.
"""
from __future__ import annotations

import html
import io
import socket
import threading
from typing import Any
from urllib.parse import quote

from metrostand.errors import UserError
from metrostand.runlog import sha256_of

from .db import Archive
from .history import K_FLAG, history, plot
from .models import Certificate, Run, Sensor

_STYLE = """body{font-family:sans-serif;margin:1.5em;color:#222}table{border-collapse:collapse;margin:.5em 0 1.5em}
td,th{border:1px solid #bbb;padding:.2em .5em;font-size:90%;text-align:right}th{background:#eee}td.l,th.l{text-align:left}
td.flag{background:#fdd;font-weight:bold}p.suspect{color:#a00;font-weight:bold}img{display:block;margin-bottom:1em}"""


def make_app(archive: Archive) -> Any:
    from starlette.applications import Starlette
    from starlette.responses import FileResponse, HTMLResponse, PlainTextResponse, Response
    from starlette.routing import Route

    def page(title: str, body: str) -> HTMLResponse:
        return HTMLResponse(f"<!DOCTYPE html><html lang=\"en\"><head><meta charset=\"utf-8\"><title>{_e(title)}</title>"
                            f"<style>{_STYLE}</style></head><body><p><a href=\"/\">archive</a></p><h1>{_e(title)}</h1>{body}</body></html>")

    def missing(what: str) -> PlainTextResponse:
        return PlainTextResponse(f"no such {what}", status_code=404)

    def index(request: Any) -> HTMLResponse:
        with archive.session() as s:
            sensors = s.query(Sensor).order_by(Sensor.type, Sensor.serial).all()
            rows = [[_link(f"/sensors/{x.id}", x.serial), _e(x.type), _e(x.vendor or ""), _e(x.model or ""),
                     str(len(x.calibrations)), str(len(x.runs))] for x in sensors]
            runs = s.query(Run).order_by(Run.started_at.desc(), Run.id.desc()).all()
            run_rows = [[_link(f"/runs/{r.id}", f"#{r.id}"), _when(r.started_at), _e(r.status), _e(r.stand or ""),
                         _e(r.procedure or ""), _e(r.sensor.serial if r.sensor else ""), _e(r.log_path)] for r in runs]
        return page("Calibration archive", "<h2>Sensors</h2>" + _table(["serial", "type", "vendor", "model", "calibrations", "runs"], rows)
                    + "<h2>Runs</h2>" + _table(["run", "started", "status", "stand", "procedure", "sensor", "log"], run_rows))

    def sensor(request: Any) -> Response:
        with archive.session() as s:
            row = s.get(Sensor, request.path_params["id"])
            if row is None:
                return missing("sensor")
            h = history(s, row)
            cal_rows = [[f"#{c.id}" + " SUSPECT" * bool(c.suspect), _when(c.calibrated_at),
                         _link(f"/runs/{c.run_id}", f"#{c.run_id}") if c.run_id else "", _e(c.format),
                         " ".join(_link(f"/certificates/{x.id}", x.path.rsplit("/", 1)[-1], cls="certificate")
                                  for x in c.certificates)] for c in h.calibrations]
            suspect = [i for i, c in enumerate(h.calibrations) if c.suspect]
            body = [_table(["calibration", "date", "run", "format", "certificates"], cal_rows, suspect, cls="calibrations"),
                    *(f'<p class="suspect">SUSPECT calibration #{h.calibrations[i].id}: {_e(h.calibrations[i].suspect)}</p>'
                      for i in suspect), "<h2>History per parameter</h2>",
                    f"<p>change: since the previous calibration, in units of the fit σ (Type A) of both calibrations, whatever u a budget gave; "
                    f"flagged beyond k = {K_FLAG:g}</p>"]
            for parameter, entries in h.parameters.items():
                body += [f"<h3 id=\"{_e(parameter)}\">{_link(f'/sensors/{row.id}/parameters/{quote(parameter)}', parameter)} "
                         f"[{_e(entries[0].unit)}]</h3>", _history_table(parameter, entries)]
        return page(f"{row.type} {row.serial}", "".join(body))

    def parameter_page(request: Any) -> Response:
        parameter = request.path_params["parameter"]
        with archive.session() as s:
            row = s.get(Sensor, request.path_params["id"])
            entries = history(s, row).parameters.get(parameter) if row else None
        if not entries:
            return missing("parameter")
        return page(f"{row.type} {row.serial}: {parameter} [{entries[0].unit}]",
                    _link(f"/sensors/{row.id}", f"all parameters of {row.serial}") + _history_table(parameter, entries)
                    + f"<img width=\"640\" height=\"320\" alt=\"trend of {_e(parameter)}\" "
                      f"src=\"/sensors/{row.id}/plots/{_e(quote(parameter))}.svg\">")

    def sensor_plot(request: Any) -> Response:
        with archive.session() as s:
            row = s.get(Sensor, request.path_params["id"])
            entries = history(s, row).parameters.get(request.path_params["parameter"]) if row else None
        if not entries:
            return missing("parameter")
        buf = io.BytesIO()
        plot(entries, request.path_params["parameter"], buf, fmt="svg")
        return Response(buf.getvalue(), media_type="image/svg+xml")

    def run(request: Any) -> Response:
        with archive.session() as s:
            r = s.get(Run, request.path_params["id"])
            if r is None:
                return missing("run")
            facts = [["log", "<br>".join(_e(p) for p in [r.log_path, *(c.path for c in r.copies)])], ["SHA-256", r.sha256 or ""], ["status", _e(r.status)], ["points", str(r.points)],
                     ["stand", _e(r.stand or "")], ["procedure", _e(r.procedure or "")], ["operator", _e(r.operator or "")],
                     ["started", _when(r.started_at)], ["ended", _when(r.ended_at)],
                     ["sensor", _link(f"/sensors/{r.sensor_id}", r.sensor.serial) if r.sensor else ""]]
            verdicts = [[_e(v.name), _e(v.outcome)] for v in r.verdicts]
        return page(f"run #{r.id}", _table(["", ""], facts) + (_table(["verdict", "outcome"], verdicts) if verdicts else ""))

    def certificate(request: Any) -> Response:
        from pathlib import Path

        with archive.session() as s:
            c = s.get(Certificate, request.path_params["id"])
        if c is None or not Path(c.path).is_file():
            return missing("certificate" if c is None else f"file {c.path} (it vanished)")
        if sha256_of(Path(c.path)) != c.sha256:
            return PlainTextResponse(f"{c.path} changed since it was registered: not served", status_code=409)
        return FileResponse(c.path, media_type=c.media_type, filename=Path(c.path).name)

    routes = [Route("/", index, methods=["GET"]), Route("/sensors/{id:int}", sensor, methods=["GET"]),
              Route("/sensors/{id:int}/parameters/{parameter}", parameter_page, methods=["GET"]),
              Route("/sensors/{id:int}/plots/{parameter}.svg", sensor_plot, methods=["GET"]),
              Route("/runs/{id:int}", run, methods=["GET"]), Route("/certificates/{id:int}", certificate, methods=["GET"])]
    return Starlette(routes=routes)


def serve(archive: Archive, port: int) -> None:
    """Serve on 127.0.0.1:``port`` (0: a free port) until interrupted (Ctrl-C: a clean stop, as ``metrostand
    emulate``); prints the address first. uvicorn runs in a thread, where it leaves the signals to the main one."""
    import uvicorn

    from metrostand.transport.emulation import serve_until_interrupted

    config = uvicorn.Config(make_app(archive), log_level="warning")
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind(("127.0.0.1", port))
        sock.listen(config.backlog)  # before the banner: a client that connects on reading it queues, not refused
    except OSError as exc:
        raise UserError(f"--port {port}: cannot listen on 127.0.0.1:{port} ({exc.strerror})",
                        hint="give another --port (0: any free one)") from None
    server = uvicorn.Server(config)
    thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, name="archive-web", daemon=True)
    thread.start()

    def stop() -> None:
        server.should_exit = True
        thread.join()

    serve_until_interrupted(stop, f"serving {archive.url} read-only at http://127.0.0.1:{sock.getsockname()[1]}/")


def _history_table(parameter: str, entries: list) -> str:
    cells = [[f"#{e.calibration}", _when(e.when), f"{e.value:.9g}", _num(e.u), _e(e.u_source),
              (f"{e.z:+.2f}" if e.z is not None else ""), "FLAG" if e.flagged else ""] for e in entries]
    flags = [i for i, e in enumerate(entries) if e.flagged]
    return _table(["calibration", "date", "value", "u", "u from", "change / σ", "flag"], cells, flags, cls="history", data=parameter)


def _e(text: Any) -> str:
    return html.escape(str(text))


def _link(href: str, text: Any, cls: str = "") -> str:
    attr = f' class="{cls}"' if cls else ""
    return f'<a href="{_e(href)}"{attr}>{_e(text)}</a>'


def _when(t: Any) -> str:
    return f"{t:%Y-%m-%d %H:%M:%S}" if t is not None else ""


def _num(x: float | None) -> str:
    return f"{x:.3g}" if x is not None else ""


def _table(head: list[str], rows: list[list[str]], flagged: list[int] = (), cls: str = "", data: str = "") -> str:
    """Cells are HTML already (text escaped by the caller); the first column is left-aligned."""
    attrs = (f" class=\"{cls}\"" if cls else "") + (f" data-parameter=\"{_e(data)}\"" if data else "")
    left = ' class="l"'
    out = [f"<table{attrs}><tr>" + "".join(f"<th{left if i == 0 else ''}>{h}</th>" for i, h in enumerate(head)) + "</tr>"]
    for n, r in enumerate(rows):
        mark = " flag" if n in flagged else ""
        out.append("<tr>" + "".join(f"<td class=\"{'l' if i == 0 else ''}{mark}\">{c}</td>" for i, c in enumerate(r)) + "</tr>")
    return "".join(out) + "</table>"

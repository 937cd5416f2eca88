"""The format of a data set, and the plugin command that handles it (``metrostand_data_handlers``).

``metrostand calibrate DATA`` and ``metrostand diagnose DATA`` find the analysis from the data: a data set's
descriptor names its format (``format: imu-dataset/1``), a run log the kinds of its stand's devices
(``runlog:<kind>``); a plugin that registered a handler for that command and format runs instead of the
command's default analysis (``export`` too).
"""
from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Iterable, Mapping, NamedTuple, TypeVar

if TYPE_CHECKING:
    from .validation import Marks

T = TypeVar("T")
RUN_LOG = "runlog:"  # the formats of a run log: this and a device kind of its stand (:func:`run_log_formats`)


class Descriptor(NamedTuple):
    """A data set descriptor as read once by :func:`descriptor`: its file, its YAML (None when there is none to read:
    run logs, which their commands read themselves, or a file not readable as YAML) and the marks of its keys."""

    file: Path
    doc: Any
    marks: Marks | None = None

    @property
    def format(self) -> str | None:
        """The ``format:`` the descriptor names; None if none."""
        return self.doc.get("format") if isinstance(self.doc, dict) else None


def descriptor(path: str | Path) -> Descriptor:
    """The data set descriptor at ``path`` (a ``.yaml`` file, or the ``dataset.yaml`` of the folder ``path``), read once."""
    p = Path(path)
    if p.is_dir():
        p = p / "dataset.yaml"
    if p.suffix not in (".yaml", ".yml") or not p.is_file():
        return Descriptor(p, None)
    import yaml

    from .validation import ValidationFailed, load_yaml_text

    try:
        doc, marks = load_yaml_text(p.read_text(encoding="utf-8"), str(p))
    except (UnicodeDecodeError, yaml.YAMLError, ValidationFailed):
        return Descriptor(p, None)  # not readable as YAML: the command's own reader says where and why
    return Descriptor(p, doc, marks)


def run_log_formats(path: str | Path, stand: bytes | None = None) -> list[str]:
    """The formats a run log (``.mcap``) holds data of: ``runlog:<kind>`` for the kind of every device of the
    stand it recorded, in the stand file's order (a plugin registers its handlers for its device kind's);
    empty for anything else. ``stand``: the log's stand attachment, when the caller has read the log already."""
    if Path(path).suffix.lower() != ".mcap":
        return []
    import yaml

    from .runlog import read_attachment

    stand = read_attachment(path, "stand") if stand is None else stand
    try:
        doc = yaml.safe_load(stand) if stand else None
    except yaml.YAMLError:
        return []
    devices = doc.get("devices") if isinstance(doc, dict) else None
    if not isinstance(devices, dict):
        return []
    kinds = [d.get("kind") for d in devices.values() if isinstance(d, dict) and isinstance(d.get("kind"), str)]
    return [f"{RUN_LOG}{k}" for k in dict.fromkeys(kinds)]


def first_known(path: str | Path, table: Mapping[str, T], prefix: str = "", stand: bytes | None = None,
                desc: Descriptor | None = None) -> T | None:
    """The entry of ``table`` (a registry category, keyed ``prefix + format``) for the data at ``path``: its data set's
    ``format:``, or the first of a run log's :func:`run_log_formats` the table has (``stand`` as there); None if none.
    ``desc``: the :func:`descriptor` of ``path``, when the caller has read it already."""
    fmt = (descriptor(path) if desc is None else desc).format
    formats = [fmt] if fmt is not None else run_log_formats(path, stand)
    return next((table[f"{prefix}{f}"] for f in formats if f"{prefix}{f}" in table), None)


def handler(command: str, path: str | Path, own: str | None = None,
            own_run_log: str | None = None) -> Callable[[argparse.Namespace], int] | None:
    """The registered handler of ``command`` for the format of the data at ``path`` (:func:`first_known`), if any.

    ``own``: the data set format the command's default analysis reads; a descriptor naming a format neither it nor a
    handler takes is then refused, listing the formats taken (before the default reader would only say it expected
    ``own``). ``own_run_log``: likewise the run-log format it reads (``runlog:KIND``); a run log of none of its
    formats that no handler takes is refused, naming its formats and what to register."""
    from .registry import default_registry

    handlers = default_registry().all("data_handlers")
    desc = descriptor(path)
    found = first_known(path, handlers, f"{command}/", desc=desc)
    formats = run_log_formats(path) if found is None and own_run_log is not None else []
    if formats and own_run_log not in formats:
        from .errors import UserError

        raise UserError(f"no plugin handles {' or '.join(formats)} for {command}", file=path,
                        hint=f"install the plugin of the run's sensor type, or register a DataHandler({command!r}, "
                             f"'{formats[-1]}', run) (docs/adding-a-sensor-type.md §7)")
    if found is None and own is not None:
        fmt = desc.format
        if fmt is not None and fmt != own:
            from .errors import UserError

            prefix = f"{command}/"
            line, col = desc.marks.at(("format",), key=True)
            known = sorted({own} | {k[len(prefix):] for k in handlers if k.startswith(prefix) and RUN_LOG not in k})
            raise UserError(f"format: {fmt!r} is no data set format that {command} takes (known: {', '.join(known)})",
                            file=desc.file, line=line, col=col,
                            hint=f"give a data set of a known format, or install the plugin that reads {fmt}")
    return found.run if found else None


# -- a data set's hash -------------------------------------------------------------------------------
def manifest(descriptor: str | Path, files: Iterable[str | Path] = ()) -> list[dict[str, str]]:
    """A data set's manifest: its descriptor and every file it references (``files``: their paths), as ``{"name",
    "sha256"}`` sorted by name, names relative to the descriptor's folder (POSIX); a file named twice is listed once."""
    import os

    from .runlog import sha256_of

    desc = Path(descriptor)
    folder = desc.parent
    names = {desc.name} | {Path(os.path.relpath(f, folder)).as_posix() for f in files}
    return [{"name": n, "sha256": sha256_of(folder / n)} for n in sorted(names)]


def manifest_sha256(entries: Iterable[dict[str, str]]) -> str:
    """The SHA-256 of a data set (docs/archive.md): of its manifest written one line a file, ``<sha256>  <name>\\n``
    (sha256sum's format), sorted by name, UTF-8."""
    import hashlib

    text = "".join(f"{e['sha256']}  {e['name']}\n" for e in sorted(entries, key=lambda e: e["name"]))
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def dataset_sha256(descriptor: str | Path, names: Iterable[str]) -> str:
    """The SHA-256 of a data set's manifest (:func:`manifest_sha256`) as its files are now, ``names`` the manifest's
    (relative to the descriptor's folder; a missing file is an OSError)."""
    folder = Path(descriptor).parent
    return manifest_sha256(manifest(descriptor, [folder / n for n in names]))

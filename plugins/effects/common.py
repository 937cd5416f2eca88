"""What every catalogue effect (docs/conventions.md §8) shares beyond :class:`model.Effect`.

A catalogue effect is built from one settings mapping (a stand file's ``effects:`` entry, a test, the
diagnosis): keys naming one of its parameters are *values to inject* (a simulator writes them into the
parameter vector with :meth:`CatalogueEffect.inject`), every other key is a fixed *setting* (an
encoder's axis and period). Per-FOV parameter values are a number (all FOVs) or ``{fov_id: value}``.
"""
from __future__ import annotations

from typing import Any, ClassVar, Mapping

import numpy as np

from metrostand.plugins.multifov.model import Effect, ParamLayout, ParamSpec


class CatalogueEffect(Effect):
    """An :class:`Effect` with injection values, realistic magnitudes and a note on what reveals it.

    ``typical``: per parameter name, the (low, high) range of realistic magnitudes in the parameter's
    unit (random draws for tests, the stated magnitude of the observability analysis is the geometric
    mean); ``signed``: parameters whose sign is drawn at random too; ``reveal``: the track change that
    makes the effect visible when the base model absorbs it.
    """

    settings_names: ClassVar[tuple[str, ...]] = ()
    typical: ClassVar[dict[str, tuple[float, float]]] = {}
    signed: ClassVar[tuple[str, ...]] = ()
    reveal: ClassVar[str] = ""
    fit_options: ClassVar[dict[str, Any]] = {}

    def __init__(self, **settings: Any) -> None:
        names = {p.name for p in self.global_params + self.fov_params}
        unknown = set(settings) - names - set(self.settings_names)
        if unknown:
            known = ", ".join(sorted(names | set(self.settings_names))) or "none"
            raise ValueError(f"effect {self.id}: unknown setting(s) {', '.join(sorted(unknown))} (known: {known})")
        self.values = {k: v for k, v in settings.items() if k in names}
        for name, value in self.values.items():
            for v in value.values() if isinstance(value, Mapping) else [value]:
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
                    raise ValueError(f"effect {self.id}: {name}: expected a finite number, got {v!r}")
        super().__init__(**{k: v for k, v in settings.items() if k not in names})

    # -- parameters ---------------------------------------------------------------------------------
    def keys(self, layout: ParamLayout) -> list[str]:
        """Keys of this effect's parameters in ``layout`` (globals, then per FOV)."""
        keys = [f"{self.id}.{p.name}" for p in self.global_params]
        keys += [f"{self.id}.{p.name}[{fid}]" for fid in layout.fov_ids for p in self.fov_params]
        return keys

    def fit_keys(self, layout: ParamLayout, geometry: Any) -> list[str]:
        """Keys to set free when this effect is fitted (all of them unless a subclass says otherwise)."""
        return self.keys(layout)

    def key_values(self, layout: ParamLayout) -> dict[str, float]:
        """The injection values as ``{layout key: value}``."""
        out: dict[str, float] = {}
        for p in self.global_params:
            if p.name in self.values:
                out[f"{self.id}.{p.name}"] = float(self.values[p.name])  # type: ignore[arg-type]
        for p in self.fov_params:
            if p.name not in self.values:
                continue
            val = self.values[p.name]
            for fid in layout.fov_ids:
                v = val.get(fid, val.get(str(fid), p.default)) if isinstance(val, Mapping) else val
                out[f"{self.id}.{p.name}[{fid}]"] = float(v)
        return out

    def inject(self, layout: ParamLayout, p: np.ndarray) -> np.ndarray:
        """``p`` with this effect's injection values written in (a copy)."""
        p = np.array(p, float)
        for key, val in self.key_values(layout).items():
            p[layout.index[key]] = val
        return p

    @classmethod
    def draw(cls, rng: np.random.Generator, fov_ids: tuple[int, ...]) -> dict[str, Any]:
        """Random realistic parameter values (log-uniform magnitude in ``typical``, random sign if signed)."""
        out: dict[str, Any] = {}
        specs = {p.name: p for p in cls.global_params + cls.fov_params}
        per_fov = {p.name for p in cls.fov_params}

        def one(name: str) -> float:
            lo, hi = cls.typical[name]
            val = float(np.exp(rng.uniform(np.log(lo), np.log(hi)))) if lo > 0 else float(rng.uniform(lo, hi))
            return val * (rng.choice([-1.0, 1.0]) if name in cls.signed else 1.0)

        for name in cls.typical:
            if name in specs:
                out[name] = {f: one(name) for f in fov_ids} if name in per_fov else one(name)
        return out

    @classmethod
    def stated(cls) -> dict[str, float]:
        """The stated magnitude of each parameter: geometric mean of its typical range."""
        return {k: float(np.sqrt(lo * hi)) if lo > 0 else 0.5 * (lo + hi) for k, (lo, hi) in cls.typical.items()}

    def describe(self) -> dict[str, object]:
        return {"id": self.id, "settings": self.settings, "values": self.values}


def spec(name: str, unit: str, scale: float, description: str) -> ParamSpec:
    """A parameter of a catalogue effect (default 0: the effect absent)."""
    return ParamSpec(name, unit, 0.0, scale, description)


def one_hot(ctx: Any, name: str, effect: Effect, shape: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray | None]:
    """A parameter's value and its one-hot derivative row broadcast to ``shape + (L,)`` (or ``None``)."""
    t = ctx.param(name, effect)
    d = None if t.d is None else np.broadcast_to(t.d, shape + (ctx.width,))
    return float(t.value), d

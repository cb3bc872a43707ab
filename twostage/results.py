"""The common face of every result: ``summary()``, ``to_dict()``, ``save()``, ``plot()`` and a short repr.

A problem type's result class subclasses :class:`Result` and implements three hooks:

* ``_export() -> dict`` - the problem type's part of ``result.json`` (JSON-able values);
* ``_summarize(data, out)`` - writes the human summary of that dict to the stream ``out``;
* ``_figures(data) -> dict[str, Figure]`` - the figures, keyed by their file name (``"trajectory.png"``).

:func:`twostage.solve` records the provenance (the configuration, where it came from, the warnings
raised while building and solving) with :meth:`Result.with_provenance`; ``to_dict()`` then is exactly
the content ``twostage solve --out DIR`` writes to ``DIR/result.json``.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

from twostage import jsonio
from twostage.environment import environment

__all__ = ["Result", "PartialResult", "save_figures"]


class PartialResult(KeyboardInterrupt):
    """Ctrl-C during a solve that has something worth saving.

    The command line writes ``result.json`` from it and exits with status 130.

    Parameters
    ----------
    result : Result
        The result over what finished (its ``to_dict()`` has ``"partial": true``).
    what : str
        What it holds (e.g. ``"3 finished trial(s)"``), for the one-line message.
    """

    def __init__(self, result: "Result", what: str):
        super().__init__(what)
        self.result, self.what = result, what


class Result:
    """Base class of the results of :func:`twostage.solve` (see the module docstring)."""

    #: the ``problem:`` type name
    kind = "problem"

    # -- hooks
    def _export(self) -> dict:  # pragma: no cover - abstract
        raise NotImplementedError

    def _summarize(self, data: Mapping, out) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def _figures(self, data: Mapping) -> dict:
        return {}

    def _repr_fields(self) -> dict:
        """A few scalars for the one-screen repr."""
        return {}

    # -- provenance
    def with_provenance(self, *, config: Mapping | None = None, source: str | None = None,
                        warnings: list | None = None, version: str | None = None) -> "Result":
        """Attach what ``result.json`` records besides the result (returns ``self``)."""
        self._provenance = {"warnings": list(warnings or []), "version": version, "config": config,
                            "config_source": source}
        return self

    @property
    def provenance(self) -> dict | None:
        """``{"warnings", "version", "config", "config_source"}``, or None outside :func:`twostage.solve`.

        :meth:`to_dict` writes these keys next to the result, plus ``environment``
        (:func:`twostage.environment.environment`: package versions, Python, platform).
        """
        return getattr(self, "_provenance", None)

    # -- the public face
    def to_dict(self) -> dict:
        """The content of ``result.json``: the result, plus the provenance when there is one.

        Returns
        -------
        dict
            Strict-JSON-able (numpy converted, no NaN/inf): what ``twostage solve --out`` writes.
        """
        data = dict(self._export())
        prov = self.provenance
        if prov is not None:
            from twostage import __version__

            data["warnings"] = prov["warnings"]
            data["version"] = prov["version"] or __version__
            data["config"] = prov["config"]
            data["config_source"] = prov["config_source"]
            data["environment"] = environment()
        return jsonio.to_jsonable(data)

    def summary(self) -> str:
        """The human summary, exactly what ``twostage solve`` prints for this result."""
        import io

        buf = io.StringIO()
        data = self.to_dict()
        self._summarize(data, buf)
        warnings = (self.provenance or {}).get("warnings") or []
        if warnings:
            total = sum(w["count"] for w in warnings)
            buf.write(f"\nWarnings raised while solving ({total}; see 'warnings' in result.json)\n")
            for w in warnings:
                buf.write(f"  {w['count']} x {w['category']} at {w['where']}: {w['message']}\n")
        return buf.getvalue()

    def plot(self) -> dict:
        """The figures: ``{file name: matplotlib.figure.Figure}`` (nothing is written or shown)."""
        return self._figures(self.to_dict())

    def save(self, out_dir: str | Path, plots: bool = True) -> list[Path]:
        """Write ``out_dir/result.json`` and (``plots``) the figures as PNG files.

        Returns
        -------
        list of Path
            The files written, ``result.json`` first.
        """
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        data = self.to_dict()
        path = out / "result.json"
        path.write_text(jsonio.dumps(data) + "\n", encoding="utf-8")
        written = [path]
        if plots:
            written += save_figures(self._figures(data), out)
        return written

    def __repr__(self) -> str:
        fields = ", ".join(f"{k}={_short(v)}" for k, v in self._repr_fields().items())
        return f"<{type(self).__name__} {self.kind}{': ' if fields else ''}{fields}>"


def save_figures(figures: Mapping[str, Any], out_dir: str | Path, *, dpi: int = 150) -> list[Path]:
    """Write each figure to ``out_dir/NAME`` and close it; returns the paths."""
    out = Path(out_dir)
    paths = []
    for name, fig in figures.items():
        path = out / name
        fig.savefig(path, dpi=dpi)
        fig.clear()
        paths.append(path)
    return paths


def _short(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    text = repr(v)
    return text if len(text) <= 60 else text[:57] + "..."

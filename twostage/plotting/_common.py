"""What the figure modules share: the stage colours, the PNG resolution, titles, the glossary of the
legends, writing a figure set."""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Mapping

from matplotlib.figure import Figure

from twostage.results import save_figures

#: colour of the outer stage (and of the time-costly / denied area)
OUTER_COLOR = "tab:blue"
#: colour of the inner stage (and of the target area)
INNER_COLOR = "tab:red"
#: resolution of the PNG files of Chapters 4-6
DPI = 150


#: the words the legends spell out (thesis Chapter 5 glossary and equations)
PSSS = "predicted set of switching states (PSSS)"
PSTS = "predicted set of terminal states (PSTS)"


def problem_name(data: Mapping) -> str:
    """What a title calls the user's problem: the configuration file's name, ``example NAME``, or ``""``.

    Parameters
    ----------
    data : mapping
        A ``result.json`` dict; its ``config_source`` (``example:NAME``, the path of the configuration,
        ``mapping``, or absent outside :func:`twostage.solve`).

    Returns
    -------
    str
        ``my.yaml`` for a file, ``example sweep-ch5`` for a shipped example, ``""`` for a mapping or no source.
    """
    src = data.get("config_source")
    if not isinstance(src, str) or not src or src == "mapping":
        return ""
    if src.startswith("example:"):
        return "example " + src[len("example:"):]
    return Path(src).name


def thesis_example(data: Mapping, chapter: int) -> bool:
    """Whether ``data`` is the shipped example of thesis Chapter ``chapter`` (``config_source`` =
    ``example:thesis-chN``): only then do titles cite the thesis's figure numbers."""
    return data.get("config_source") == f"example:thesis-ch{int(chapter)}"


def figure_title(data: Mapping, text: str, chapter: int, figure: str | None = None) -> str:
    """A figure title: ``text (cf. thesis Fig. F)`` on the thesis example of the chapter, else ``NAME: text``.

    Parameters
    ----------
    data : mapping
        The ``result.json`` dict (its ``config_source``).
    text : str
        What the figure shows.
    chapter : int
        The thesis chapter of the example (4, 5 or 6).
    figure : str, optional
        The thesis figure number (``"4.5"``); without it a thesis example's title is ``text``.

    Returns
    -------
    str
        The title; a mapping or a result without provenance gives ``text`` alone.
    """
    if thesis_example(data, chapter):
        return f"{text} (cf. thesis Fig. {figure})" if figure else text
    name = problem_name(data)
    return f"{name}: {text}" if name else text


def result_dict(result: Any) -> dict:
    """The ``result.json`` dict of ``result``: the dict itself, or ``result.to_dict()``."""
    if isinstance(result, Mapping):
        return dict(result)
    if hasattr(result, "to_dict"):
        return dict(result.to_dict())
    raise TypeError(f"expected a result or its result.json dict, got {type(result).__name__}")


def write_figures(figures: Mapping[str, Figure], out_dir: str | os.PathLike, dpi: int) -> list[Path]:
    """Create ``out_dir`` if needed and write ``figures`` into it (:func:`twostage.results.save_figures`)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    return save_figures(figures, out, dpi=dpi)

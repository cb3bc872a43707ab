"""What the figure modules share: the stage colours, the PNG resolution, writing a figure set."""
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

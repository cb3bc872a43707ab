"""A sphinx-gallery image scraper for twostage's figures.

``Result.plot()`` returns ``{file name: matplotlib.figure.Figure}`` built with matplotlib's object
API (no pyplot), which the default scraper does not see. This one shows, after each code block,
every ``Figure`` that the block bound to a variable (directly, or as a value of a dict, list or
tuple) and that was not shown before, in the order the variables were bound. Names starting with
``_`` are skipped (``_figures = result.plot()`` keeps all figures without showing them); pyplot
figures are left to sphinx-gallery's matplotlib scraper.
"""
from __future__ import annotations

import weakref
from pathlib import PurePosixPath

_SHOWN: "weakref.WeakSet" = weakref.WeakSet()


def _figures(value, depth: int = 0):
    from matplotlib.figure import Figure

    if isinstance(value, Figure):
        yield value
    elif depth < 2 and isinstance(value, dict):
        for v in value.values():
            yield from _figures(v, depth + 1)
    elif depth < 2 and isinstance(value, (list, tuple)):
        for v in value:
            yield from _figures(v, depth + 1)


def scraper(block, block_vars, gallery_conf, **kwargs):
    """Save the block's new figures as PNG files and return the reST that shows them."""
    from sphinx_gallery.scrapers import figure_rst

    paths = block_vars["image_path_iterator"]
    rst = []
    for name, value in list(block_vars["example_globals"].items()):
        if name.startswith("_"):
            continue
        for fig in _figures(value):
            if fig in _SHOWN or getattr(fig.canvas, "manager", None) is not None:
                continue  # shown before, or a pyplot figure (the matplotlib scraper shows those)
            _SHOWN.add(fig)
            path = PurePosixPath(next(paths))
            fig.savefig(path, dpi=100)
            rst.append(figure_rst([path], gallery_conf["src_dir"]))
    return "".join(rst)


def _get_sg_image_scraper():
    return scraper

"""Progress bars for long runs (Monte Carlo trials, quadrotor flights), on :mod:`tqdm.auto`.

The studies report progress through one small protocol: an optional ``start(label)`` when a run of
``total`` tasks begins, ``progress(done, total, record)`` after every finished task (in completion
order) and an optional ``finish()`` at the end.  :class:`ProgressBar` implements it with a tqdm bar
(a widget in a Jupyter notebook, a ``\\r`` line on a terminal); :func:`as_progress` turns the
``progress=`` argument of :func:`twostage.solve` (``True``, ``False``/``None`` or such an object) into
one.
"""
from __future__ import annotations

import sys
from typing import Any, TextIO

from tqdm.auto import tqdm

from twostage.errors import ConfigError

__all__ = ["ProgressBar", "as_progress"]


class ProgressBar:
    """The progress protocol on a :class:`tqdm.auto.tqdm` bar.

    Parameters
    ----------
    stream : file-like, optional
        Where the bar is drawn (default ``sys.stderr``).
    unit : str
        What is counted (``"trial"``, ``"flight"``).
    only_tty : bool
        Draw nothing when ``stream`` is not a terminal (the command line: a redirected stderr stays
        clean). False draws always (``twostage.solve(..., progress=True)``, e.g. in a notebook).
    **tqdm_options
        Passed to :class:`tqdm.auto.tqdm` (e.g. ``mininterval``, ``leave``).

    Notes
    -----
    One bar per ``start``; ``__call__`` without a ``start`` opens an unlabelled bar. A bar is closed by
    ``finish`` (or by the next ``start``), leaving nothing on a terminal (``leave=False``).
    """

    def __init__(self, stream: TextIO | None = None, *, unit: str = "trial", only_tty: bool = True,
                 **tqdm_options: Any):
        self.stream = sys.stderr if stream is None else stream
        self.unit = unit
        try:
            tty = bool(self.stream.isatty())
        except (AttributeError, ValueError):
            tty = False
        self.disabled = only_tty and not tty
        self.label = ""
        self.options = tqdm_options
        self._bar: Any = None

    def start(self, label: str) -> None:
        """Begin a labelled run (closes the previous bar)."""
        self.finish()
        self.label = label

    def __call__(self, done: int, total: int, record: Any = None) -> None:
        """``done`` of ``total`` tasks have finished (``record``: the last one, unused)."""
        if self.disabled:
            return
        if self._bar is None or self._bar.total != total:
            self.finish_bar()
            self._bar = tqdm(total=total, desc=self.label or None, unit=self.unit, file=self.stream,
                             **{"leave": False, "dynamic_ncols": True, **self.options})
        self._bar.update(done - self._bar.n)

    def finish_bar(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None

    def finish(self) -> None:
        """End the current run (the bar is removed)."""
        self.finish_bar()


def as_progress(progress: Any, *, unit: str = "trial") -> Any:
    """The progress object for a ``progress=`` argument.

    Parameters
    ----------
    progress : bool, None or object
        ``True``: a :class:`ProgressBar` drawn on ``sys.stderr`` (or as a notebook widget) even when
        it is not a terminal; ``False`` or ``None``: no progress; anything else is returned as is (a
        callable ``progress(done, total, record)``, optionally with ``start(label)``/``finish()``, which
        are added as no-ops when missing).
    unit : str
        What is counted, for a new bar.

    Returns
    -------
    object or None
        None, or an object with ``start(label)``, ``__call__(done, total, record)`` and ``finish()``.

    Raises
    ------
    ConfigError
        ``progress`` is none of these (one line naming ``progress``).
    """
    if progress is True:
        return ProgressBar(unit=unit, only_tty=False)
    if progress is False or progress is None:
        return None
    if not callable(progress):
        raise ConfigError(f"progress: expected True, False, None or a callable, got {type(progress).__name__}")
    if hasattr(progress, "start") and hasattr(progress, "finish"):
        return progress
    return _Callback(progress)


class _Callback:
    """A plain ``progress(done, total, record)`` callable with no-op ``start``/``finish``."""

    def __init__(self, fn: Any):
        self.fn = fn

    def start(self, label: str) -> None:
        pass

    def __call__(self, done: int, total: int, record: Any = None) -> None:
        self.fn(done, total, record)

    def finish(self) -> None:
        pass

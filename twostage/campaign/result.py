"""The campaign front door: :func:`run_sweep` does what ``twostage sweep`` does and returns a
:class:`CampaignResult` (``summary()``, ``to_dict()``, ``plot()``, ``save()``, a short repr).

The rows and the manifest are written to the campaign directory as the trials finish (see
:mod:`twostage.campaign.store`); the result summarises them: the rates per grid cell
(:mod:`twostage.campaign.summary`) and what this run did (:class:`~twostage.campaign.run.CampaignRun`).
"""
from __future__ import annotations

import math
import os
import shutil
from pathlib import Path
from typing import Any, Callable, Mapping

from twostage.campaign.run import CampaignRun, run_campaign
from twostage.campaign.spec import Campaign, load_campaign
from twostage.campaign.store import MANIFEST_FILE, ROWS_FILE, TrialStore, latest_rows
from twostage.campaign.summary import CampaignSummary, format_summary, summarize_campaign
from twostage.errors import ConfigError
from twostage.examples import example_path, list_examples
from twostage.parallel import Executor, _import_distributed, make_executor
from twostage.progress import as_progress
from twostage.results import PartialResult, Result, save_figures

__all__ = ["CampaignResult", "run_sweep", "resolve_campaign", "executor_factory"]


def resolve_campaign(config: Any) -> Campaign:
    """A :class:`Campaign` from a loaded campaign, a mapping, a YAML path or an example name.

    Parameters
    ----------
    config : Campaign, mapping, str, os.PathLike or resource
        A string that is not an existing file but names an embedded example (``sweep-ch5``) is that
        example (its source is then ``example:NAME``).

    Returns
    -------
    Campaign
    """
    if isinstance(config, Campaign):
        return config
    if isinstance(config, Mapping):
        return load_campaign(config)
    if isinstance(config, str) and not os.path.exists(config) and config in list_examples():
        return load_campaign(example_path(config), label=f"example:{config}")
    if isinstance(config, (str, os.PathLike)):
        return load_campaign(config, label=str(config))
    if hasattr(config, "read_text"):                  # an importlib resource
        return load_campaign(config)
    raise ConfigError(f"config: expected a campaign, a mapping, a file path or an example name, got "
                      f"{type(config).__name__}")


def executor_factory(campaign: Campaign, workers: int | None = None,
                     scheduler: Any = None) -> Callable[[], Executor]:
    """The executor of a sweep, made only when there is something to run.

    Parameters
    ----------
    campaign : Campaign
        Its ``sweep.workers`` / ``sweep.scheduler`` apply when neither ``workers`` nor ``scheduler``
        is given.
    workers : int, optional
        Worker processes (a local pool, or the LocalCluster with ``scheduler="local"``; default one per
        CPU; 1: in-process).
    scheduler : optional
        Dask: ``"local"``, a scheduler address (``tcp://HOST:8786``) or a ``distributed.Client``.

    Returns
    -------
    callable
        ``factory() -> Executor`` (see :func:`twostage.parallel.make_executor`).

    Raises
    ------
    ConfigError
        Invalid settings, or a scheduler without Dask installed (before anything runs).
    """
    if workers is not None and workers < 1:
        raise ConfigError(f"workers: must be at least 1, got {workers}")
    if workers is not None or scheduler is not None:
        origin = ""
    else:
        workers, scheduler, origin = campaign.workers, campaign.scheduler, "sweep."
    if scheduler is not None and scheduler != "local" and workers is not None:
        if origin:
            raise ConfigError(f"sweep.workers: not with sweep.scheduler {scheduler} (the cluster's workers are used; "
                              "sweep.workers applies to the local pool or sweep.scheduler local)")
        raise ConfigError(f"workers: not with scheduler={scheduler} (the cluster's workers are used; workers=N "
                          "applies to the local pool or scheduler=local)")
    if scheduler is not None:
        _import_distributed()          # a missing Dask is an input error before anything runs
    return lambda: make_executor(None, workers=workers, scheduler=scheduler)


def run_sweep(config: Any, out_dir: str | os.PathLike, *, workers: int | None = None, scheduler: Any = None,
              resume: bool = False, max_trials: int | None = None, retry_errors: bool = False,
              progress: Any = None) -> "CampaignResult":
    """Run a Monte Carlo campaign as ``twostage sweep`` does: the unfinished trials, one row each
    appended to ``out_dir/trials.jsonl`` as it finishes (``out_dir/campaign.json``: the manifest).

    Parameters
    ----------
    config : Campaign, mapping, str or os.PathLike
        A ``denied_area`` configuration with a ``sweep`` section (a YAML path, a mapping, an example
        name such as ``sweep-ch5``) or a campaign from :func:`~twostage.campaign.load_campaign`.
    out_dir : str or os.PathLike
        The campaign directory. It must not hold a campaign unless ``resume``.
    workers, scheduler : optional
        The executor (:func:`executor_factory`; default: the file's ``sweep.workers`` /
        ``sweep.scheduler``, else a process pool with one worker per CPU).
    resume : bool
        Continue the campaign in ``out_dir``: only trials without a row run.
    max_trials : int, optional
        Run at most this many trials now.
    retry_errors : bool
        With ``resume``: also rerun the trials whose row has an error.
    progress : bool or callable, optional
        As for :func:`twostage.solve`: ``True`` draws a progress bar (:class:`twostage.progress.ProgressBar`),
        ``False``/None nothing; a callable ``progress(done, to_run, row)`` is called after every
        finished trial.  Its optional methods: ``start(label)`` / ``finish()`` around the trials (the
        progress protocol), ``begin(campaign)`` once the configuration and options are checked, and
        ``plan(info)`` once the plan is known (``info``: ``planned``, ``finished_before``, ``to_run``,
        ``dropped_partial``, ``executor``: the Executor or None when nothing runs).

    Returns
    -------
    CampaignResult
        The rates per cell over every row in ``out_dir`` and what this run did.

    Raises
    ------
    ConfigError
        Invalid spec or options (one line naming the key or option), before anything runs.
    PartialResult
        Ctrl-C: ``.result`` is the CampaignResult of the rows written so far (continue with
        ``resume=True``).
    twostage.parallel.ExecutorError
        A worker process died or the scheduler went away (the finished rows are kept).
    """
    if max_trials is not None and max_trials < 1:
        raise ConfigError(f"max_trials: must be at least 1, got {max_trials}")
    if retry_errors and not resume:
        raise ConfigError("retry_errors: only with resume=True")
    campaign = resolve_campaign(config)
    factory = executor_factory(campaign, workers, scheduler)
    directory = Path(out_dir)
    if directory.exists() and not directory.is_dir():
        raise ConfigError(f"out_dir: {out_dir} exists and is not a directory")
    bar = as_progress(progress, unit="trial")
    begin, plan = getattr(progress, "begin", None), getattr(progress, "plan", None)
    if begin is not None:
        begin(campaign)

    def on_start(info: dict) -> None:
        if plan is not None:
            plan(info)
        if bar is not None and info["to_run"]:
            bar.start(f"sweep {campaign.source}")

    try:
        run = run_campaign(campaign, directory, factory, resume=resume, max_trials=max_trials,
                           retry_errors=retry_errors, progress=bar, on_start=on_start)
    finally:
        if bar is not None:
            bar.finish()
    result = CampaignResult(summarize_campaign(directory), run=run, campaign=campaign)
    if run.interrupted:
        raise PartialResult(result, f"{run.ran} trial(s) of this run saved, {run.remaining} left (continue "
                                    "with resume=True)")
    return result


class CampaignResult(Result):
    """A campaign directory summarised: the rates per grid cell and (after :func:`run_sweep`) what
    the run did.

    Attributes
    ----------
    table : CampaignSummary
        The rates per group (:func:`~twostage.campaign.summarize_campaign`).
    run : CampaignRun or None
        What :func:`run_sweep` did (None for :meth:`from_directory`).
    campaign : Campaign or None
        The campaign that ran (None for :meth:`from_directory`).

    ``to_dict()`` holds ``kind`` (``"campaign"``), ``source``, ``campaign`` (``cells``,
    ``replicates``, ``trials``, ``seed``, ``common_random_numbers``, ``grid``, ``random``,
    ``samples``), the table (``directory``, ``axes``, ``groups``, ``total``, ``notes``: see
    :class:`CampaignSummary`) and ``run`` (None, or ``planned``, ``finished_before``, ``ran``,
    ``errors``, ``remaining``, ``interrupted``, ``dropped_partial`` and ``timing``: ``executor``,
    ``workers``, ``wall_s``, ``trials_per_s``).
    """

    kind = "campaign"

    def __init__(self, table: CampaignSummary, *, run: CampaignRun | None = None, campaign: Campaign | None = None):
        self.table, self.run, self.campaign = table, run, campaign

    @classmethod
    def from_directory(cls, directory: str | os.PathLike, *, x: str | None = None, y: str | None = None,
                       bins: int = 4) -> "CampaignResult":
        """The result of the campaign stored in ``directory`` (what ``twostage sweep-summary`` shows).

        Parameters
        ----------
        directory : str or os.PathLike
            A campaign directory.
        x, y : str, optional
            Axes to put first (the heat map's columns and rows). With a grid the other grid
            parameters stay axes; without one the first remaining random parameter fills up to two.
        bins : int
            Bins per random parameter when the campaign has no grid.

        Returns
        -------
        CampaignResult
        """
        axes = None
        if x is not None or y is not None:
            s0 = summarize_campaign(directory, bins=bins)
            names = s0.available
            for opt, val in (("x", x), ("y", y)):
                if val is not None and val not in names:
                    raise ConfigError(f"{opt}: {val!r} is not a parameter of this campaign (axes: "
                                      f"{', '.join(names) or 'none'})")
            if x is not None and x == y:
                raise ConfigError("y: must differ from x")
            chosen = [a for a in (x, y) if a is not None]
            rest = [a.name for a in s0.axes if a.name not in chosen]
            axes = chosen + rest if s0.manifest.get("grid") else chosen + rest[: max(0, 2 - len(chosen))]
        return cls(summarize_campaign(directory, axes=axes, bins=bins))

    @property
    def directory(self) -> Path:
        """The campaign directory."""
        return self.table.directory

    def rows(self) -> list[dict]:
        """The stored rows, the last one per trial, in ``(cell, replicate)`` order."""
        latest = latest_rows(TrialStore(self.directory).read_rows())
        return [latest[k] for k in sorted(latest)]

    def heatmap(self, *, x: str | None = None, y: str | None = None, metric: str = "success"):
        """The heat map of a rate per cell (:func:`twostage.plotting.campaign.figure_heatmap`).

        Parameters
        ----------
        x, y : str, optional
            The axes of the columns and rows (default: the first two).
        metric : str
            ``success``, ``proper_switch`` or ``target_reached``.

        Returns
        -------
        matplotlib.figure.Figure
        """
        from twostage.plotting.campaign import figure_heatmap  # matplotlib is heavy: loaded on use

        return figure_heatmap(self.table, x=x, y=y, metric=metric)

    def save_heatmap(self, path: str | os.PathLike, *, x: str | None = None, y: str | None = None,
                     metric: str = "success") -> Path:
        """Write :meth:`heatmap` to the PNG file ``path`` (what ``twostage sweep-summary`` writes).

        Returns
        -------
        Path
            ``path``.
        """
        from twostage.plotting import campaign as plots  # matplotlib is heavy: loaded on use

        path = Path(path)
        figure = self.heatmap(x=x, y=y, metric=metric)
        path.parent.mkdir(parents=True, exist_ok=True)
        written, = save_figures({path.name: figure}, path.parent, dpi=plots.DPI)
        return written

    # -- Result hooks
    def _export(self) -> dict:
        m = self.table.manifest
        cells = len(m.get("cells", []))
        replicates = int(m.get("replicates", 1))
        data = {"kind": self.kind, "source": m.get("source"),
                "campaign": {"cells": cells, "replicates": replicates, "trials": cells * replicates,
                             "seed": m.get("seed"), "common_random_numbers": bool(m.get("common_random_numbers")),
                             "grid": m.get("grid") or {}, "random": m.get("random") or {},
                             "samples": m.get("samples", 0)}}
        data.update(self.table.to_dict())
        r = self.run
        data["run"] = None if r is None else {
            "planned": r.planned, "finished_before": r.finished_before, "ran": r.ran, "errors": r.errors,
            "remaining": r.remaining, "interrupted": r.interrupted, "dropped_partial": r.dropped_partial,
            "timing": {"executor": r.executor, "workers": r.workers, "wall_s": r.wall_s,
                       "trials_per_s": r.trials_per_s}}
        return data

    def _summarize(self, data: Mapping, out) -> None:
        run = data.get("run")
        if run is not None:
            if run["ran"]:
                t = run["timing"]
                rate = math.nan if t["trials_per_s"] is None else t["trials_per_s"]
                out.write(f"ran {run['ran']} trial{'s' if run['ran'] != 1 else ''} in {t['wall_s']:.1f} s "
                          f"({rate:.3g} trials/s, {t['executor']}); {run['errors']} with an error\n")
            elif not run["interrupted"]:
                out.write("nothing to run: every trial is finished\n")
            out.write("\n")
        out.write(format_summary(data) + "\n")
        for note in data["notes"]:
            out.write(f"note: {note}\n")

    def _figures(self, data: Mapping) -> dict:
        if not self.table.total["finished"]:
            return {}
        return {"heatmap-success.png": self.heatmap()}

    def _repr_fields(self) -> dict:
        t = self.table.total
        fields = {"directory": str(self.directory), "finished": f"{t['finished']}/{t['planned']}",
                  "success_rate": t["success_rate"]}
        if self.run is not None:
            fields["ran"] = self.run.ran
        return fields

    def save(self, out_dir: str | os.PathLike | None = None, plots: bool = True) -> list[Path]:
        """Write the heat map as ``twostage sweep`` does (``heatmap-success.png``, when a trial finished).

        Parameters
        ----------
        out_dir : str or os.PathLike, optional
            Default: the campaign directory. Another directory also gets copies of ``campaign.json``
            and ``trials.jsonl`` (the campaign directory has them as the trials finish).
        plots : bool
            Write the heat map.

        Returns
        -------
        list of Path
            The files written.
        """
        out = self.directory if out_dir is None else Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        written: list[Path] = []
        if out.resolve() != self.directory.resolve():
            for name in (MANIFEST_FILE, ROWS_FILE):
                if (self.directory / name).exists():
                    written.append(Path(shutil.copyfile(self.directory / name, out / name)))
        if plots and self.table.total["finished"]:
            written.append(self.save_heatmap(out / "heatmap-success.png"))
        return written

"""Monte Carlo campaigns: a base ``denied_area`` configuration swept over a grid or random samples of
parameters, run as independent trials on any :mod:`twostage.parallel` executor, stored one JSON line
per trial so that a stopped campaign resumes where it stopped (``docs/campaigns.md``).

Modules, in the order data flows:

* :mod:`~twostage.campaign.spec` - the ``sweep`` section checked and expanded into cells and trials
  with their seeds (:func:`load_campaign`, :class:`Campaign`);
* :mod:`~twostage.campaign.store` - ``campaign.json`` and ``trials.jsonl``, resume checks
  (:class:`TrialStore`);
* :mod:`~twostage.campaign.run` - the trial task and :func:`run_campaign`;
* :mod:`~twostage.campaign.summary` - rates per grid cell (:func:`summarize_campaign`,
  :func:`format_summary`);
* :mod:`~twostage.campaign.result` - :func:`run_sweep` (what ``twostage sweep`` does) and
  :class:`CampaignResult`.

The names below are loaded on first use (``from twostage import campaign`` stays light: running
trials needs CasADi).
"""
from __future__ import annotations

from twostage._lazy import lazy_exports

#: public name -> module that defines it
_EXPORTS = {
    # spec
    "PARAMETERS": "spec", "DISTRIBUTIONS": "spec", "MAX_CAMPAIGN_TRIALS": "spec", "Cell": "spec", "Trial": "spec",
    "Campaign": "spec", "load_campaign": "spec",
    # store
    "ROWS_FILE": "store", "MANIFEST_FILE": "store", "TrialStore": "store",
    # run
    "TIMING_FIELDS": "run", "ROW_FIELDS": "run", "CACHE_SIZE": "run", "clear_cache": "run", "trial_task": "run",
    "run_trial": "run", "comparable": "run", "iter_rows": "run", "CampaignRun": "run", "run_campaign": "run",
    # summary
    "Axis": "summary", "CampaignSummary": "summary", "summarize_campaign": "summary",
    "format_summary": "summary",
    # result
    "CampaignResult": "result", "run_sweep": "result", "resolve_campaign": "result", "executor_factory": "result",
}

__all__ = list(_EXPORTS)


__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)

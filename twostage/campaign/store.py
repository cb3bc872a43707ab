"""The campaign store: ``DIR/campaign.json`` (the manifest) and ``DIR/trials.jsonl`` (one row per
finished trial), and the checks of a resumed campaign.

Rows are appended and fsync'ed as trials finish.  A truncated last line (a crash mid-write) is
dropped on resume (and cut off before appending); a resumed campaign must have the same base
configuration, campaign seed and parameters of every stored cell (adding replicates or random
samples is allowed).  The row and manifest formats are described in ``docs/campaigns.md``.
"""
from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Iterable, Mapping, Sequence

from twostage.campaign.spec import Campaign, Cell, canonical, one_line
from twostage.errors import ConfigError

__all__ = ["ROWS_FILE", "MANIFEST_FILE", "TrialStore", "latest_rows", "check_resume"]

#: The rows, one JSON object per line.
ROWS_FILE = "trials.jsonl"
#: The manifest.
MANIFEST_FILE = "campaign.json"


class TrialStore:
    """``DIR/campaign.json`` + ``DIR/trials.jsonl`` (one JSON object per line, appended, fsync'ed).

    Parameters
    ----------
    directory : str or os.PathLike
        The campaign directory (created when something is written).
    fsync : bool
        ``os.fsync`` after every appended row (a crash loses at most the row being written).

    Attributes
    ----------
    dropped_partial : bool
        The last :meth:`read_rows` ignored a truncated last line.
    """

    def __init__(self, directory: str | os.PathLike, *, fsync: bool = True):
        self.dir = Path(directory)
        self.rows_path = self.dir / ROWS_FILE
        self.manifest_path = self.dir / MANIFEST_FILE
        self.fsync = fsync
        self._fh = None
        self.dropped_partial = False

    def exists(self) -> bool:
        """The directory holds a campaign (a manifest, or rows)."""
        return self.manifest_path.exists() or (self.rows_path.exists() and self.rows_path.stat().st_size > 0)

    # -- reading
    def read_manifest(self) -> dict | None:
        """The manifest, or None when there is none (a ConfigError when it is unreadable)."""
        if not self.manifest_path.exists():
            return None
        try:
            data = json.loads(self.manifest_path.read_text(encoding="utf-8"))
        except (OSError, ValueError) as err:
            raise ConfigError(f"{self.manifest_path}: cannot read the campaign manifest ({one_line(err)})") from None
        if not isinstance(data, dict) or "cells" not in data:
            raise ConfigError(f"{self.manifest_path}: not a campaign manifest")
        return data

    def _scan(self) -> tuple[list[dict], int, bool]:
        """Rows, the byte length of the part to keep, whether an incomplete last line was dropped.

        The last line may be cut off by a crash (no newline, or not valid JSON): it is dropped; a
        complete last row without its newline is kept.  A bad line before the last one is an error."""
        if not self.rows_path.exists():
            return [], 0, False
        try:
            data = self.rows_path.read_bytes()
        except OSError as err:
            raise ConfigError(f"{self.rows_path}: cannot read ({err.strerror or err})") from None
        rows: list[dict] = []
        pos, lineno = 0, 0
        while pos < len(data):
            nl = data.find(b"\n", pos)
            end = len(data) if nl < 0 else nl
            raw = data[pos:end]
            lineno += 1
            is_last = nl < 0 or not data[nl + 1:].strip()
            if raw.strip():
                try:
                    row = json.loads(raw.decode("utf-8"))
                    if not isinstance(row, dict) or "cell" not in row or "replicate" not in row:
                        raise ValueError("not a trial row")
                except (ValueError, UnicodeDecodeError) as err:
                    if is_last:
                        return rows, pos, True
                    raise ConfigError(f"{self.rows_path}: line {lineno} is not a trial row ({one_line(err)}); "
                                      "only a truncated last line is tolerated") from None
                rows.append(row)
            if nl < 0:
                return rows, len(data), False
            pos = nl + 1
        return rows, pos, False

    def read_rows(self) -> list[dict]:
        """Every complete row in file order (a truncated last line is ignored)."""
        rows, _, partial = self._scan()
        self.dropped_partial = partial
        return rows

    # -- writing
    def write_manifest(self, manifest: Mapping) -> None:
        """Replace the manifest atomically (written to a temporary file, then renamed)."""
        self.dir.mkdir(parents=True, exist_ok=True)
        tmp = self.manifest_path.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(manifest, indent=1, allow_nan=False) + "\n", encoding="utf-8")
        os.replace(tmp, self.manifest_path)

    def open(self) -> None:
        """Open for appending; a dropped partial last line is cut off, a complete one gets its newline."""
        self.dir.mkdir(parents=True, exist_ok=True)
        _, keep, _ = self._scan()
        if self.rows_path.exists():
            with open(self.rows_path, "r+b") as fh:
                fh.truncate(keep)
                if keep:
                    fh.seek(keep - 1)
                    if fh.read(1) != b"\n":
                        fh.seek(keep)
                        fh.write(b"\n")
        self._fh = open(self.rows_path, "a", encoding="utf-8")

    def append(self, row: Mapping) -> None:
        """Append one row (compact strict JSON and a newline), flushed and (``fsync``) synced."""
        if self._fh is None:
            self.open()
        self._fh.write(json.dumps(row, allow_nan=False, separators=(",", ":")) + "\n")
        self._fh.flush()
        if self.fsync:
            os.fsync(self._fh.fileno())

    def close(self) -> None:
        """Close the rows file (idempotent)."""
        if self._fh is not None:
            self._fh.close()
            self._fh = None

    def __enter__(self) -> "TrialStore":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def latest_rows(rows: Iterable[Mapping]) -> dict[tuple[int, int], dict]:
    """(cell, replicate) -> the last row written for it."""
    out: dict[tuple[int, int], dict] = {}
    for r in rows:
        out[(int(r["cell"]), int(r["replicate"]))] = dict(r)
    return out


def check_resume(campaign: Campaign, store: TrialStore, manifest: Mapping | None, rows: Sequence[Mapping]) -> None:
    """Refuse to resume a different campaign.

    Parameters
    ----------
    campaign : Campaign
        The campaign to run now.
    store : TrialStore
        Its directory.
    manifest : mapping or None
        The stored manifest (None: rows without a manifest are refused, an empty store is fine).
    rows : sequence of mapping
        The stored rows.

    Raises
    ------
    ConfigError
        ``resume: ...`` when the base configuration, the campaign seed (or common random numbers) or
        the parameters of a stored cell differ.
    """
    where = str(store.dir)
    if manifest is None:
        if rows:
            raise ConfigError(f"resume: {store.rows_path} has rows but no {MANIFEST_FILE}; not a campaign directory")
        return
    if manifest.get("base_hash") != campaign.base_hash:
        raise ConfigError(f"resume: {where} holds a campaign of another base configuration (the configuration "
                          "outside sweep changed); use a new out_dir")
    if manifest.get("seed") != campaign.seed or \
            bool(manifest.get("common_random_numbers")) != campaign.common_random_numbers:
        raise ConfigError(f"resume: {where} was run with campaign seed {manifest.get('seed')} "
                          f"(common_random_numbers {str(bool(manifest.get('common_random_numbers'))).lower()}); "
                          "the seeds must not change within a campaign")
    old = {int(c["cell"]): c["params"] for c in manifest.get("cells", [])}
    for r in list(latest_rows(rows).values()):
        old.setdefault(int(r["cell"]), r.get("params"))
    for i, params in sorted(old.items()):
        if i >= len(campaign.cells) or canonical(campaign.cells[i].params) != canonical(params):
            now = campaign.cells[i].label if i < len(campaign.cells) else "not in the spec"
            was = Cell(i, params or {}, {}).label
            raise ConfigError(f"resume: cell {i} of {where} was {was}, is now {now}; the grid changed "
                              "(only replicates and random samples may be added); use a new out_dir")

"""Reading the bat data set of Chapter 2 (one CSV per trial plus a trials file).

Nothing here writes files. :func:`load_dataset` returns the parsed recordings and, for
every file that cannot be used, one :class:`Skipped` entry with a one-line reason; it
raises :class:`twostage.ConfigError` only when the data directory itself or its trials
file is unusable. The format is documented in ``docs/bat.md``:

* ``DATA_DIR/trials.csv`` (or ``trials.yaml`` / ``trials.yml``) - one entry per trial:
  ``trial`` id, denied-area ``radius`` (m), ``speaker`` (did the white noise play?),
  target position ``target_x, target_y, target_z`` (m), optional ``file`` (default
  ``<trial>.csv``); a data set marked ``synthetic`` (YAML key, or CSV column) is reported
  as synthetic everywhere.
* ``DATA_DIR/<trial>.csv`` - a header row with the columns ``t, x, y, z`` (seconds,
  metres; any order, case-insensitive, extra columns ignored), one row per Vicon frame
  (200 Hz). Lines starting with ``#`` are comments.
"""
from __future__ import annotations

import csv
import math
import re
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Iterable, Mapping

import numpy as np

from twostage.errors import ConfigError

__all__ = [
    "TRIALS_FILES",
    "DATA_COLUMNS",
    "MIN_SAMPLES",
    "TrialSpec",
    "Recording",
    "Skipped",
    "BatDataset",
    "BadFile",
    "find_trials_file",
    "read_trials_file",
    "read_recording",
    "load_dataset",
    "example_dir",
    "parse_speaker",
]

#: Names accepted for the trials file, in this order (only one may be present).
TRIALS_FILES = ("trials.csv", "trials.yaml", "trials.yml")
#: Required columns of a trial recording.
DATA_COLUMNS = ("t", "x", "y", "z")
#: Fewest samples a recording must have: two windows of the 10-sample moving average (0.1 s at 200 Hz).
MIN_SAMPLES = 20

_TRUE = {"true", "yes", "y", "1", "on", "plays", "play", "played", "noise", "white noise"}
_FALSE = {"false", "no", "n", "0", "off", "silent", "quiet", "none"}
_ID_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]*$")


class BadFile(Exception):
    """A recording that cannot be used; ``str(err)`` is the one-line reason."""


@dataclass(frozen=True)
class TrialSpec:
    """One trial of the trials file.

    ``speaker`` is True when the white noise played (experiment group), False for the silent
    control group. ``target`` is the mealworm position (m); the denied ball of ``radius`` (m)
    is centred on it.
    """

    id: str
    radius: float
    speaker: bool
    target: np.ndarray
    file: str
    line: int | None = None

    @property
    def condition(self) -> str:
        return "plays" if self.speaker else "silent"


@dataclass
class Recording:
    """A parsed trial recording: times ``t`` (k,) in s and raw positions ``xyz`` (k, 3) in m."""

    spec: TrialSpec
    path: Path
    t: np.ndarray
    xyz: np.ndarray
    comments: list[str] = field(default_factory=list)


@dataclass(frozen=True)
class Skipped:
    """A file (or a listed trial) that was not analysed, with the one-line reason."""

    file: str
    reason: str
    trial: str | None = None

    def to_dict(self) -> dict:
        return {"file": self.file, "trial": self.trial, "reason": self.reason}

    def line(self, prog: str = "twostage bat") -> str:
        return f"{prog}: skipped {self.file}: {self.reason}"


@dataclass
class BatDataset:
    """Everything read from a data directory."""

    directory: Path
    trials_file: Path
    specs: list[TrialSpec]
    recordings: list[Recording]
    skipped: list[Skipped]
    synthetic: bool = False
    description: str = ""
    meta: dict = field(default_factory=dict)


# ----------------------------------------------------------------------------- helpers
def parse_speaker(value: Any, where: str) -> bool:
    """``True``/``False`` from a bool, 0/1, or words such as ``plays``/``silent``, ``yes``/``no``."""
    if isinstance(value, bool):
        return value
    if isinstance(value, (int, float)) and value in (0, 1):
        return bool(value)
    text = str(value).strip().lower()
    if text in _TRUE:
        return True
    if text in _FALSE:
        return False
    raise ConfigError(f"{where}: speaker must be plays/silent (or true/false, yes/no, 1/0), got {value!r}")


def _number(value: Any, where: str) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"{where}: must be a number, got {value!r}") from None
    if not math.isfinite(x):
        raise ConfigError(f"{where}: must be finite, got {value!r}")
    return x


def _flag(value: Any, where: str) -> bool:
    if isinstance(value, bool):
        return value
    text = str(value).strip().lower()
    if text in ("true", "yes", "1", "y"):
        return True
    if text in ("false", "no", "0", "n", ""):
        return False
    raise ConfigError(f"{where}: must be true or false, got {value!r}")


def _spec(raw: Mapping, where: str, line: int | None, target_radius: float) -> TrialSpec:
    tid = raw.get("id", raw.get("trial"))
    if tid is None or str(tid).strip() == "":
        raise ConfigError(f"{where}: missing trial id ('trial' column / 'id' key)")
    tid = str(tid).strip()
    if not _ID_RE.match(tid):
        raise ConfigError(f"{where}: trial id {tid!r} may contain only letters, digits, '.', '_' and '-'")
    if "radius" not in raw or raw["radius"] in (None, ""):
        raise ConfigError(f"{where} (trial {tid}): missing radius")
    radius = _number(raw["radius"], f"{where} (trial {tid}): radius")
    if not radius > target_radius:
        raise ConfigError(f"{where} (trial {tid}): radius must exceed the target radius {target_radius:g} m, "
                          f"got {radius:g}")
    if "speaker" not in raw or raw["speaker"] in (None, ""):
        raise ConfigError(f"{where} (trial {tid}): missing speaker")
    speaker = parse_speaker(raw["speaker"], f"{where} (trial {tid})")
    if "target" in raw:
        tgt = raw["target"]
        if not isinstance(tgt, (list, tuple)) or len(tgt) != 3:
            raise ConfigError(f"{where} (trial {tid}): target must be a list [x, y, z], got {tgt!r}")
        target = [_number(c, f"{where} (trial {tid}): target") for c in tgt]
    else:
        missing = [k for k in ("target_x", "target_y", "target_z") if raw.get(k) in (None, "")]
        if missing:
            raise ConfigError(f"{where} (trial {tid}): missing {', '.join(missing)}")
        target = [_number(raw[k], f"{where} (trial {tid}): {k}") for k in ("target_x", "target_y", "target_z")]
    file = raw.get("file")
    file = f"{tid}.csv" if file in (None, "") else str(file).strip()
    if "/" in file or "\\" in file or not file.lower().endswith(".csv"):
        raise ConfigError(f"{where} (trial {tid}): file must be a .csv name in the data directory, got {file!r}")
    return TrialSpec(tid, radius, speaker, np.array(target, dtype=float), file, line)


def _noncomment_lines(text: str) -> Iterable[tuple[int, str]]:
    for number, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if stripped and not stripped.startswith("#"):
            yield number, line


def _read_text(path: Path) -> str:
    return path.read_text(encoding="utf-8-sig")


# ----------------------------------------------------------------------------- trials file
def find_trials_file(data_dir: str | Path) -> Path:
    """The trials file of ``data_dir``; :class:`ConfigError` if the directory or the file is missing."""
    d = Path(data_dir)
    if not d.exists():
        raise ConfigError(f"DATA_DIR: {d} does not exist")
    if not d.is_dir():
        raise ConfigError(f"DATA_DIR: {d} is not a directory")
    try:
        names = {p.name for p in d.iterdir()}
    except OSError as err:
        raise ConfigError(f"DATA_DIR: cannot read {d}: {err.strerror or err}") from None
    found = [n for n in TRIALS_FILES if n in names]
    if not found:
        raise ConfigError(f"DATA_DIR: no trials file in {d} (expected one of {', '.join(TRIALS_FILES)})")
    if len(found) > 1:
        raise ConfigError(f"DATA_DIR: {d} has more than one trials file ({', '.join(found)}); keep one")
    return d / found[0]


def read_trials_file(path: str | Path, *, target_radius: float = 0.1) -> tuple[list[TrialSpec], dict]:
    """Parse a trials file (CSV or YAML). Returns ``(specs, meta)``; ``meta`` holds ``synthetic``
    (bool), ``description`` (str) and any other top-level YAML keys. Any problem raises
    :class:`ConfigError` naming the file and line/entry."""
    path = Path(path)
    try:
        text = _read_text(path)
    except (OSError, UnicodeDecodeError) as err:
        raise ConfigError(f"trials file: cannot read {path}: {getattr(err, 'strerror', None) or err}") from None
    name = path.name
    if path.suffix.lower() == ".csv":
        specs, meta = _trials_csv(text, name, target_radius)
    else:
        specs, meta = _trials_yaml(text, name, target_radius)
    if not specs:
        raise ConfigError(f"trials file {name}: lists no trials")
    seen: dict[str, str] = {}
    files: dict[str, str] = {}
    for s in specs:
        if s.id in seen:
            raise ConfigError(f"trials file {name}: trial id {s.id!r} is listed twice")
        seen[s.id] = s.id
        key = s.file.lower()
        if key in files:
            raise ConfigError(f"trials file {name}: trials {files[key]!r} and {s.id!r} name the same file {s.file}")
        if key in TRIALS_FILES:
            raise ConfigError(f"trials file {name}: trial {s.id!r} cannot use the trials file as its data file")
        files[key] = s.id
    return specs, meta


def _trials_csv(text: str, name: str, target_radius: float) -> tuple[list[TrialSpec], dict]:
    lines = list(_noncomment_lines(text))
    if not lines:
        raise ConfigError(f"trials file {name}: empty (needs a header row)")
    header_line, header = lines[0]
    cols = [c.strip().lower() for c in next(csv.reader([header]))]
    required = ["trial", "radius", "speaker", "target_x", "target_y", "target_z"]
    missing = [c for c in required if c not in cols]
    if missing:
        raise ConfigError(f"trials file {name}: header (line {header_line}) lacks column(s) {', '.join(missing)}")
    specs, synthetic = [], False
    for number, line in lines[1:]:
        values = next(csv.reader([line]))
        if len(values) != len(cols):
            raise ConfigError(f"trials file {name} line {number}: expected {len(cols)} fields, got {len(values)}")
        raw = {c: v.strip() for c, v in zip(cols, values)}
        where = f"trials file {name} line {number}"
        if "synthetic" in raw:
            synthetic = _flag(raw["synthetic"], f"{where}: synthetic") or synthetic
        specs.append(_spec(raw, where, number, target_radius))
    return specs, {"synthetic": synthetic, "description": ""}


def _trials_yaml(text: str, name: str, target_radius: float) -> tuple[list[TrialSpec], dict]:
    import yaml

    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f" line {mark.line + 1}" if mark is not None else ""
        problem = getattr(err, "problem", None) or str(err).splitlines()[0]
        raise ConfigError(f"trials file {name}{where}: invalid YAML ({problem})") from None
    if isinstance(doc, list):
        doc = {"trials": doc}
    if not isinstance(doc, Mapping) or not isinstance(doc.get("trials"), list):
        raise ConfigError(f"trials file {name}: expected a mapping with a 'trials' list")
    specs = []
    for i, raw in enumerate(doc["trials"]):
        where = f"trials file {name} trials[{i}]"
        if not isinstance(raw, Mapping):
            raise ConfigError(f"{where}: expected a mapping with id, radius, speaker, target")
        specs.append(_spec(raw, where, None, target_radius))
    meta = {k: v for k, v in doc.items() if k != "trials"}
    meta["synthetic"] = _flag(doc.get("synthetic", False), f"trials file {name}: synthetic")
    meta["description"] = str(doc.get("description", "") or "")
    return specs, meta


# ----------------------------------------------------------------------------- recordings
def read_recording(path: str | Path, *, min_samples: int = MIN_SAMPLES) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Parse one trial CSV; returns ``t`` (k,), ``xyz`` (k, 3) and the comment lines.

    Raises :class:`BadFile` with a one-line reason for: an unreadable file, missing columns,
    rows with missing / non-numeric / NaN / infinite values, fewer than ``min_samples`` rows,
    or a time column that is not strictly increasing.
    """
    path = Path(path)
    try:
        text = _read_text(path)
    except UnicodeDecodeError:
        raise BadFile("not a UTF-8 text file") from None
    except OSError as err:
        raise BadFile(f"cannot read: {err.strerror or err}") from None
    comments = [ln.strip().lstrip("#").strip() for ln in text.splitlines() if ln.strip().startswith("#")]
    lines = list(_noncomment_lines(text))
    if not lines:
        raise BadFile("empty file (no header row with columns t, x, y, z)")
    header_line, header = lines[0]
    cols = [c.strip().lower() for c in next(csv.reader([header]))]
    missing = [c for c in DATA_COLUMNS if c not in cols]
    if missing:
        shown = ", ".join(c for c in cols if c) or "none"
        raise BadFile(f"missing column(s) {', '.join(missing)} (header has {shown})")
    idx = [cols.index(c) for c in DATA_COLUMNS]
    rows, bad = [], []
    for number, line in lines[1:]:
        values = next(csv.reader([line]))
        try:
            row = [float(values[i]) for i in idx]
        except (IndexError, ValueError):
            bad.append(number)
            continue
        if not all(math.isfinite(x) for x in row):
            bad.append(number)
            continue
        rows.append(row)
    if bad:
        s = "s" if len(bad) > 1 else ""
        raise BadFile(f"{len(bad)} row{s} with NaN, missing or non-numeric values (first at line {bad[0]})")
    if len(rows) < min_samples:
        raise BadFile(f"too few samples: {len(rows)} (need at least {min_samples})")
    data = np.array(rows, dtype=float)
    t = data[:, 0]
    dt = np.diff(t)
    if np.any(dt <= 0):
        k = int(np.argmax(dt <= 0))
        raise BadFile(f"time column t is not strictly increasing (t = {t[k]:g} then {t[k + 1]:g})")
    return t, data[:, 1:], comments


def load_dataset(data_dir: str | Path, *, min_samples: int = MIN_SAMPLES, target_radius: float = 0.1) -> BatDataset:
    """Read the trials file and every recording of ``data_dir``.

    Raises :class:`ConfigError` (one line) only for a missing/unreadable directory or a
    missing/malformed trials file. Bad recordings, CSV files whose trial is not in the trials
    file (unknown trial ids) and trials listed without a file are returned in ``skipped``.
    """
    d = Path(data_dir)
    tfile = find_trials_file(d)
    specs, meta = read_trials_file(tfile, target_radius=target_radius)
    by_file = {s.file.lower(): s for s in specs}
    try:
        csvs = sorted(p for p in d.iterdir() if p.suffix.lower() == ".csv" and p.name.lower() not in TRIALS_FILES)
    except OSError as err:
        raise ConfigError(f"DATA_DIR: cannot read {d}: {err.strerror or err}") from None
    present = {p.name.lower(): p for p in csvs}
    skipped: list[Skipped] = []
    recordings: list[Recording] = []
    for p in csvs:
        if p.name.lower() not in by_file:
            skipped.append(Skipped(p.name, f"unknown trial id {p.stem!r} (not listed in {tfile.name})"))
    for s in specs:
        p = present.get(s.file.lower())
        if p is None:
            skipped.append(Skipped(s.file, f"trial {s.id!r} is listed in {tfile.name} but the file is missing",
                                   trial=s.id))
            continue
        if not p.is_file():
            skipped.append(Skipped(s.file, "not a regular file", trial=s.id))
            continue
        try:
            t, xyz, comments = read_recording(p, min_samples=min_samples)
        except BadFile as err:
            skipped.append(Skipped(p.name, str(err), trial=s.id))
            continue
        recordings.append(Recording(s, p, t, xyz, comments))
    skipped.sort(key=lambda k: (k.file.lower(), k.reason))
    return BatDataset(d, tfile, specs, recordings, skipped, bool(meta.get("synthetic", False)),
                      str(meta.get("description", "")), meta)


def example_dir() -> Path:
    """Directory of the shipped synthetic data set (``twostage/examples/bat_synthetic``)."""
    trav = resources.files("twostage.examples").joinpath("bat_synthetic")
    path = Path(str(trav))
    if not path.is_dir():
        raise ConfigError("--example: the synthetic bat data set is not installed as a directory "
                          f"({trav}); reinstall twostage")
    return path

"""The on-disk data layout: the one module that knows file names and formats (docs/data-format.md).

BIDS-shaped: ``<study>/sub-<label>/ses-<NN>/sub-<label>_ses-<NN>_<suffix>``. TSV and JSON files are
written atomically (temporary file, fsync, rename); nothing is opened for overwrite in place.
Missing values are ``n/a``.
"""

from __future__ import annotations

import json
import os
import re
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from study.errors import StudyError

NA = "n/a"
SUBJECT_RE = re.compile(r"^sub-[A-Za-z0-9]+$")
FILE_MODE = 0o600
DIR_MODE = 0o700


def check_subject(subject: str) -> str:
    """A participant id in the `sub-<label>` pattern (letters and digits only: no names)."""
    if not SUBJECT_RE.match(subject or ""):
        raise StudyError(
            f"participant id {subject!r} does not follow the pattern sub-<label> "
            "(letters and digits only, e.g. sub-01)"
        )
    return subject


def session_label(session: int | str) -> str:
    """'ses-01' for 1 or '1' or 'ses-01'."""
    text = str(session)
    if text.startswith("ses-"):
        text = text[4:]
    if not text.isdigit() or int(text) < 1:
        raise StudyError(f"session {session!r} must be a positive whole number")
    return f"ses-{int(text):02d}"


@dataclass(frozen=True)
class SessionPaths:
    """Where one subject's session lives and the names of its files."""

    study_dir: Path
    subject: str
    session: str  # 'ses-01'

    @property
    def dir(self) -> Path:
        return self.study_dir / self.subject / self.session

    def _file(self, suffix: str) -> Path:
        return self.dir / f"{self.subject}_{self.session}_{suffix}"

    @property
    def session_json(self) -> Path:
        return self._file("session.json")

    @property
    def journal(self) -> Path:
        return self._file("journal.jsonl")

    @property
    def trials_tsv(self) -> Path:
        return self._file("trials.tsv")

    @property
    def ratings_tsv(self) -> Path:
        return self._file("ratings.tsv")

    @property
    def telemetry_dir(self) -> Path:
        return self.dir / "telemetry"

    @property
    def can_log_dir(self) -> Path:
        return self.dir / "can"

    def telemetry_file(self, condition: str, trial: str, attempt: int) -> Path:
        name = f"{self.subject}_{self.session}_cond-{condition}_trial-{trial}_attempt-{attempt}_telemetry.parquet"
        return self.telemetry_dir / name

    def can_log_file(self, extension: str = "blf") -> Path:
        return self.can_log_dir / f"{self.subject}_{self.session}_can.{extension}"


@dataclass(frozen=True)
class StudyPaths:
    """The files at the top of a study folder."""

    dir: Path

    @property
    def dataset_description(self) -> Path:
        return self.dir / "dataset_description.json"

    @property
    def participants_tsv(self) -> Path:
        return self.dir / "participants.tsv"

    @property
    def participants_json(self) -> Path:
        return self.dir / "participants.json"

    @property
    def ledger(self) -> Path:
        return self.dir / "counterbalance_ledger.jsonl"

    @property
    def derivatives(self) -> Path:
        return self.dir / "derivatives"

    def session(self, subject: str, session: int | str) -> SessionPaths:
        return SessionPaths(self.dir, check_subject(subject), session_label(session))

    def sessions(self) -> Iterator[SessionPaths]:
        """Every session folder that has a session.json, in subject then session order."""
        if not self.dir.is_dir():
            return
        for sub in sorted(p for p in self.dir.iterdir() if p.is_dir() and SUBJECT_RE.match(p.name)):
            for ses in sorted(p for p in sub.iterdir() if p.is_dir() and p.name.startswith("ses-")):
                paths = SessionPaths(self.dir, sub.name, ses.name)
                if paths.session_json.exists():
                    yield paths


def ensure_dir(path: Path) -> Path:
    """Create a folder (and parents) readable by its owner only."""
    path.mkdir(parents=True, exist_ok=True, mode=DIR_MODE)
    os.chmod(path, DIR_MODE)
    return path


def atomic_write_text(path: Path, text: str) -> None:
    """Write a whole file atomically: temporary file in the same folder, fsync, rename, fsync dir."""
    ensure_dir(path.parent)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.fchmod(fd, FILE_MODE)
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    fsync_dir(path.parent)


def fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def atomic_write_json(path: Path, obj: Any) -> None:
    atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=False, default=str) + "\n")


def _cell(value: Any) -> str:
    if value is None:
        return NA
    if isinstance(value, float) and value != value:  # nan
        return NA
    if isinstance(value, bool):
        return "true" if value else "false"
    text = str(value)
    if "\t" in text or "\n" in text:
        raise ValueError(f"a TSV cell may not hold a tab or newline: {text!r}")
    return text


def atomic_write_tsv(path: Path, columns: list[str], rows: list[dict[str, Any]]) -> None:
    """A TSV with a header; missing values as n/a."""
    lines = ["\t".join(columns)]
    lines += ["\t".join(_cell(row.get(c)) for c in columns) for row in rows]
    atomic_write_text(path, "\n".join(lines) + "\n")


def read_json(path: Path) -> dict:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise StudyError(f"{path} does not exist") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise StudyError(f"{path} is not valid JSON ({exc})") from None


def read_tsv(path: Path):
    """A TSV as a pandas DataFrame, with n/a as missing."""
    import pandas as pd

    return pd.read_csv(path, sep="\t", na_values=[NA], keep_default_na=False)

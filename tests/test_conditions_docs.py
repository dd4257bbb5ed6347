"""docs/model.md lists every parameter of the plant, the laws and the walls with its default."""

import dataclasses
import re
from pathlib import Path

import pytest

from conditions.fields import describe
from conditions.laws import LAWS
from conditions.params import SECTIONS
from conditions.walls import WallParams

DOC = (Path(__file__).resolve().parents[1] / "docs" / "model.md").read_text()


def _table(prefix: str) -> str:
    start = DOC.index(f"**`[{prefix}]`**")
    end = DOC.find("\n**`[", start + 1)
    return DOC[start:end if end > 0 else None]


def _fmt(v) -> str:
    return str(v).lower() if isinstance(v, bool) else (f"{v:.6g}" if isinstance(v, float) else str(v))


@pytest.mark.parametrize("prefix, cls", [*((f"plant.{n}", c) for n, c in SECTIONS.items()),
                                         *((f"conditions.{i}", c.Params) for i, c in LAWS.items())])
def test_every_field_is_documented_with_its_default(prefix, cls):
    table = _table(prefix)
    for row in describe(cls):
        assert re.search(rf"\| `{row['name']}` \| {re.escape(_fmt(row['default']))} \|", table), (prefix, row["name"])


def test_the_lock_table_is_documented():
    table = _table("lock")
    for key, value in WallParams().to_mapping().items():
        assert re.search(rf"\| `{key}` \| {_fmt(value)} \|", table), key
    assert len(WallParams().to_mapping()) == len(dataclasses.fields(WallParams))

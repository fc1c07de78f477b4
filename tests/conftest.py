"""Shared fixtures: the shipped configs and scenario TOML variants written to ``tmp_path``."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCENARIO_DIR = ROOT / "configs" / "scenarios"
MAP_DIR = ROOT / "configs" / "maps"
SHIPPED_SCENARIOS = ("800-dynamic", "800-partial", "office-dynamic", "office-partial",
                     "office-unknown")
BASE_SCENARIO = SCENARIO_DIR / "office-dynamic.toml"


def set_field(text: str, table: str, key: str, value: str | None) -> str:
    """``text`` with ``key = value`` in ``[table]`` (replaced, added, or removed if None).

    ``value`` is TOML source (``'"10"'``, ``"nan"``, ``"[1.0, 2.0]"``). A missing table is
    appended. Raises if asked to remove a key that is not there, so edits never silently
    do nothing.
    """
    lines = text.splitlines()
    header = re.compile(r"^\s*\[")
    try:
        start = next(i for i, ln in enumerate(lines) if ln.strip() == f"[{table}]")
    except StopIteration:
        if value is None:
            raise AssertionError(f"no table [{table}] to remove {key} from") from None
        return text.rstrip("\n") + f"\n\n[{table}]\n{key} = {value}\n"
    end = next((i for i in range(start + 1, len(lines)) if header.match(lines[i])), len(lines))
    pat = re.compile(rf"^\s*{re.escape(key)}\s*=")
    hit = [i for i in range(start + 1, end) if pat.match(lines[i])]
    if hit:
        if value is None:
            del lines[hit[0]]
        else:
            lines[hit[0]] = f"{key} = {value}"
    elif value is None:
        raise AssertionError(f"[{table}] has no key {key}")
    else:
        lines.insert(start + 1, f"{key} = {value}")
    return "\n".join(lines) + "\n"


def hidden_box(lo, hi) -> str:
    """A ``[[hidden]]`` table to append to a scenario's text."""
    return f"\n[[hidden]]\nmin = [{lo[0]!r}, {lo[1]!r}]\nmax = [{hi[0]!r}, {hi[1]!r}]\n"


@pytest.fixture
def base_text() -> str:
    """The text of the shipped ``office-dynamic`` scenario."""
    return BASE_SCENARIO.read_text()


@pytest.fixture
def write_scenario(tmp_path):
    """``write_scenario(text, name="variant.toml") -> Path`` of the file written."""

    def write(text: str, name: str = "variant.toml") -> Path:
        p = tmp_path / name
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)
        return p

    return write

"""The file references hold every key the parsers accept, and nothing else.

``docs/reference/scenario-files.md`` and ``docs/reference/mission-files.md``
document each key in a Markdown table row whose first cell is
```table.key```; the parsers expose the keys they accept per table
(:data:`trajopt_sat.scenario_file.KEYS`, :data:`trajopt_sat.mission.spec.KEYS`,
built from the schemas their readers check files against).
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from trajopt_sat.mission import MissionFileError, parse_mission
from trajopt_sat.mission import spec
from trajopt_sat.scenario import Scenario
from trajopt_sat import scenario_file

ROOT = Path(__file__).resolve().parents[1]
PAGES = {"scenario-files.md": scenario_file.KEYS, "mission-files.md": spec.KEYS}


def documented(page: str) -> set[str]:
    text = (ROOT / "docs" / "reference" / page).read_text()
    return set(re.findall(r"^\|\s*`([a-z0-9_]+\.[a-z0-9_]+)`\s*\|", text, flags=re.M))


def accepted(keys: dict) -> set[str]:
    return {f"{table}.{key}" for table, names in keys.items() for key in names}


@pytest.mark.parametrize("page", sorted(PAGES))
def test_every_accepted_key_is_documented_and_every_documented_key_accepted(page):
    docs, parser = documented(page), accepted(PAGES[page])
    assert parser - docs == set(), f"accepted but not in docs/reference/{page}"
    assert docs - parser == set(), f"in docs/reference/{page} but not accepted"


def test_the_key_sets_are_the_readers_schemas():
    # a key outside KEYS is refused by the reader, so KEYS is what the reader accepts
    with pytest.raises(scenario_file.ScenarioFileError, match=r"<scenario>:2: scenario.colour: unknown key"):
        Scenario.from_toml('[scenario]\ncolour = "red"\nmap = "builtin:park"\n[[vehicles]]\n')
    with pytest.raises(MissionFileError, match=r"<mission>:12: prior.colour: unknown key"):
        parse_mission('[mission]\nduration = 60.0\n[scenario]\nname = "park"\n[planner]\nname = "ladder"\n'
                      '[horizon]\npolicy = "none"\n[targets]\ncount = 1\n[prior]\ncolour = 1\n')
    assert scenario_file.KEYS == {t: frozenset(k) for t, k in scenario_file.SCHEMA.items()}
    assert spec.KEYS == {t: frozenset(k) for t, k in spec._SCHEMA.items()}

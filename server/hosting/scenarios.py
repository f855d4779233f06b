"""The scenarios the server offers: the TOML files of one folder (the repo's
scenarios/), by name (the file's stem)."""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

from twin import scenario as scn
from twin.errors import ScenarioError
from twin.folders import NamedFiles


class ScenarioRegistry(NamedFiles):
    def __init__(self, folder: Path):
        super().__init__(folder, ".toml", "scenario")

    def load(self, name: str, overrides: dict[str, Any] | None = None) -> scn.Scenario:
        path = self.path(name)
        try:
            return scn.load(path, overrides, source=f"scenario {name}")
        except (OSError, UnicodeDecodeError) as err:
            raise ScenarioError(f"cannot read scenario {name!r}: {getattr(err, 'strerror', None) or err}") from None

    def summary(self, name: str) -> dict[str, Any]:
        """Name, title, description and rows of one file, or why it does not load."""
        out: dict[str, Any] = {"name": name, "valid": True, "error": None}
        try:
            sc = self.load(name)
        except ScenarioError as err:
            out.update(valid=False, error=str(err), title=None, description=None, rows=[])
            return out
        out.update(title=sc.scenario.name, description=sc.scenario.description,
                   rows=[r.label for r in sc.rows], campaign={"trials": sc.campaign.trials,
                                                              "seed": sc.campaign.seed})
        return out

    def detail(self, name: str) -> dict[str, Any]:
        """The validated scenario (every parameter, defaults filled in) and the file's text."""
        sc = self.load(name)
        text = self.path(name).read_text(encoding="utf-8")
        try:
            raw = tomllib.loads(text)
        except tomllib.TOMLDecodeError:
            raw = {}
        return {"name": name, "title": sc.scenario.name, "description": sc.scenario.description,
                "parameters": sc.model_dump(mode="json"), "file_keys": sorted(raw), "toml": text}

"""The scenarios the server offers: the TOML files of one folder (the repo's
scenarios/), by name (the file's stem)."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path
from typing import Any

from twin import scenario as scn
from twin.errors import ScenarioError, UnknownName

NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.\-]{0,127}")


class ScenarioRegistry:
    def __init__(self, folder: Path):
        self.folder = Path(folder)

    def names(self) -> list[str]:
        if not self.folder.is_dir():
            return []
        return sorted(p.stem for p in self.folder.glob("*.toml") if p.is_file())

    def path(self, name: str) -> Path:
        names = self.names()
        if not isinstance(name, str) or not NAME.fullmatch(name) or name not in names:
            raise UnknownName("scenario", name, names)
        return self.folder / f"{name}.toml"

    def load(self, name: str, overrides: dict[str, Any] | None = None) -> scn.Scenario:
        path = self.path(name)
        try:
            return scn.load(path, overrides)
        except (OSError, UnicodeDecodeError) as err:
            raise ScenarioError(f"cannot read scenario {name!r}: {err}") from None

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

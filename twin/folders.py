"""A folder of named files: the files of one folder with one suffix, by name
(the file's stem). The scenario folders (the command line's lookup, the
server's registry) and the server's recordings are each one of these. And
`writable_folder`: a folder made, and checked, before anything is to go in it."""

from __future__ import annotations

import os
import re
from pathlib import Path

from .errors import TwinError, UnknownName


def writable_folder(folder: Path, what: str) -> Path:
    """Make `folder` (`what` names it in errors: "the sweep's folder") if need be;
    one that cannot be made or written into is a TwinError saying why, raised
    before the work whose files it is to hold, not after it."""
    if folder.exists() and not folder.is_dir():
        raise TwinError(f"{what} {str(folder)!r} is a file")
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise TwinError(f"cannot make {what} {str(folder)!r}: {err.strerror or err}") from None
    if not os.access(folder, os.W_OK | os.X_OK):
        raise TwinError(f"cannot write into {what} {str(folder)!r}: permission denied")
    return folder

#: a name that is safe as a file's stem (no path separators, no leading dot)
NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.\-]{0,127}")


class NamedFiles:
    def __init__(self, folder: str | Path, suffix: str, what: str, listed: int | None = None):
        """`what` names a file in errors ("scenario", "session"); an UnknownName lists
        the valid names, the last `listed` of them if given."""
        self.folder, self.suffix, self.what, self.listed = Path(folder), suffix, what, listed

    def names(self) -> list[str]:
        if not self.folder.is_dir():
            return []
        return sorted(p.name[: -len(self.suffix)] for p in self.folder.glob(f"*{self.suffix}")
                      if p.is_file() and NAME.fullmatch(p.name[: -len(self.suffix)]))

    def find(self, name: str) -> Path | None:
        """The file of `name`, or None."""
        if isinstance(name, str) and NAME.fullmatch(name):
            p = self.folder / f"{name}{self.suffix}"
            if p.is_file():
                return p
        return None

    def path(self, name: str) -> Path:
        """The file of a name that exists (UnknownName, listing the valid ones, otherwise)."""
        p = self.find(name)
        if p is None:
            names = self.names()
            raise UnknownName(self.what, name, names if self.listed is None else names[-self.listed:])
        return p

    def new_path(self, name: str) -> Path:
        return self.folder / f"{name}{self.suffix}"

"""Archive safety: refuse FMU/SSP archives with members that would escape the extraction folder."""
from __future__ import annotations

import zipfile
from pathlib import Path, PurePosixPath, PureWindowsPath


class UnsafeArchiveError(ValueError):
    """An archive member has an absolute path or a `..` component."""


def unsafe_members(path) -> list[str]:
    """Names of the members of the zip archive `path` that are absolute or contain `..`."""
    bad = []
    with zipfile.ZipFile(path) as archive:
        for name in archive.namelist():
            posix, windows = PurePosixPath(name), PureWindowsPath(name)
            if posix.is_absolute() or windows.is_absolute() or windows.drive or ".." in posix.parts \
                    or ".." in windows.parts:
                bad.append(name)
    return bad


def check_archive(path) -> None:
    """Raise `UnsafeArchiveError` naming the first unsafe member, before anything is extracted."""
    path = Path(path)
    if not zipfile.is_zipfile(path):
        raise UnsafeArchiveError(f"{path}: not a zip archive")
    bad = unsafe_members(path)
    if bad:
        raise UnsafeArchiveError(f"{path}: refused, unsafe archive member {bad[0]!r} "
                                 f"(absolute path or '..'; {len(bad)} such member(s))")

"""Files the commands write: checked before the work that fills them, so a wrong path is one line
at the start, never a result lost at the end."""

from __future__ import annotations

import os
from pathlib import Path

from .errors import InputFileError


def check_output_file(path: str | Path, option: str) -> Path:
    """``path`` as a :class:`~pathlib.Path` if a file can be written there (its folder exists and is
    writable, it is not a folder, an existing file is writable); else :class:`InputFileError`
    naming ``option`` (e.g. ``"--json"``)."""
    target = Path(path)
    if str(path) == "" or target.is_dir():
        raise InputFileError(f"{option} {path}: is a folder; give a file name")
    parent = target.parent
    if not parent.exists():
        raise InputFileError(f"{option} {path}: the folder {parent} does not exist")
    if not parent.is_dir():
        raise InputFileError(f"{option} {path}: {parent} is not a folder")
    if not os.access(parent, os.W_OK) or (target.exists() and not os.access(target, os.W_OK)):
        raise InputFileError(f"{option} {path}: not writable")
    return target


def read_text(path: str | Path, kind: str) -> str:
    """The UTF-8 text at ``path``; :class:`InputFileError` naming the file when it is missing, a
    folder (``kind`` says what was expected, e.g. ``"JSON file"``), unreadable or not UTF-8."""
    try:
        return Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputFileError(f"{path}: file not found") from None
    except IsADirectoryError:
        raise InputFileError(f"{path}: is a folder, not a {kind}") from None
    except PermissionError:
        raise InputFileError(f"{path}: not readable (permission denied)") from None
    except UnicodeDecodeError as exc:
        raise InputFileError(f"{path}: not UTF-8 text (byte {exc.start})") from None
    except OSError as exc:
        raise InputFileError(f"{path}: cannot be read ({exc.strerror or exc})") from None


def read_toml(path: str | Path) -> dict:
    """The TOML document at ``path``; :class:`InputFileError` naming the file when it cannot be
    read (:func:`read_text`) or is not valid TOML."""
    import tomllib

    text = read_text(path, "TOML file")
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputFileError(f"{path}: not valid TOML ({exc})") from None
    except RecursionError:
        raise InputFileError(f"{path}: nested too deep") from None

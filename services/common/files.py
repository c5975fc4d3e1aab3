"""Reading the files a user hands over (scenarios, configs): text or a one-line refusal.

A file that is not UTF-8 text, or not the TOML it claims to be, is refused with a
`FileRefused` naming the file (and the field when one is wrong); the command line turns
it into one line on stderr and exit status 2, never a traceback.
"""

import math
import tomllib
from pathlib import Path


class FileRefused(ValueError):
    """A file that cannot be used; str is "FILE: FIELD: PROBLEM" (field may be empty)."""

    def __init__(self, file: str, field: str, problem: str):
        super().__init__(f"{file}: {field}: {problem}" if field else f"{file}: {problem}")
        self.file, self.field, self.problem = file, field, problem


def read_text(path) -> str:
    """The file's text; FileRefused when it cannot be read or is not UTF-8 text."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as e:
        raise FileRefused(str(p), "", e.strerror or str(e)) from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise FileRefused(
            str(p), "", f"not UTF-8 text (byte 0x{data[e.start]:02x} at offset {e.start})"
        ) from None
    if "\0" in text:
        raise FileRefused(str(p), "", f"not text (a NUL byte at offset {text.index(chr(0))})")
    return text


def read_toml(path) -> dict:
    """The file as TOML; FileRefused when it is not UTF-8 text or not TOML."""
    text = read_text(path)
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise FileRefused(str(path), "", f"not TOML: {e}") from None


def _kind(value) -> str:
    if isinstance(value, bool):
        return "boolean"
    if isinstance(value, int | float):
        return "number"
    return type(value).__name__


def check_like(file: str, table: str, layer: dict, defaults: dict) -> None:
    """Each value of `layer` has the kind of its default (a number for a number), finite."""
    for name, value in layer.items():
        if name not in defaults:
            continue  # unknown names are the caller's to refuse
        want, got = _kind(defaults[name]), _kind(value)
        if want != got:
            raise FileRefused(file, f"{table}.{name}", f"expected a {want}, got a {got}")
        if got == "number" and not math.isfinite(value):
            raise FileRefused(file, f"{table}.{name}", f"{value} is not finite")

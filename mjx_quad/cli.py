"""Argument checks shared by the command-line tools: each bad value fails at parse time, in one line
that names it and what is allowed, before any compiling or writing."""

from __future__ import annotations

import argparse
from pathlib import Path


def positive_int(text: str) -> int:
    """argparse type: an integer > 0."""
    try:
        value = int(text)
    except ValueError:
        value = 0  # not an integer: the same one-line error as a non-positive one
    if value <= 0:
        raise argparse.ArgumentTypeError(f"expected an integer > 0, got {text!r}")
    return value


def positive_ints(text: str) -> list[int]:
    """argparse type: comma-separated integers > 0, at least one (e.g. 1024,4096)."""
    try:
        values = [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") from None
    if not values or min(values) <= 0:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers > 0, got {text!r}")
    return values


def names(valid: tuple[str, ...]):
    """argparse type: a comma-separated, non-empty subset of `valid`."""

    def parse(text: str) -> list[str]:
        chosen = [x.strip() for x in text.split(",") if x.strip()]
        if not chosen:
            raise argparse.ArgumentTypeError(f"expected one or more of {', '.join(valid)}, got {text!r}")
        for name in chosen:
            if name not in valid:
                raise argparse.ArgumentTypeError(f"unknown name {name!r}; valid: {', '.join(valid)}")
        return chosen

    return parse


def output_file_problem(flag: str, path: str | None) -> str | None:
    """Why `path` cannot be written as a file (its folder is missing, or it is a folder), else None;
    asked before the work whose result it will hold."""
    if path is None:
        return None
    target = Path(path)
    if target.is_dir():
        return f"{flag} {path!r} is a directory; name a file"
    if not target.resolve().parent.is_dir():
        return f"{flag} {path!r}: directory {str(target.parent)!r} does not exist"
    return None

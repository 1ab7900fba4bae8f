"""Rewrite a downloaded wheel without some of its folders, so the GPU call's carry fits 64 MiB.

mujoco_mjx 3.17.0 ships 6.3 MB (compressed) of test models under `mujoco/mjx/test_data/`, a third of
the wheels a call carries. Only MJX's own tests and speed tool read them; nothing that `train`,
`evaluate`, `bench` or `checkpoint` imports does. The wheel is rewritten in place, its RECORD left
without the dropped files, so pip installs it as before:

    python experiments/gpu/slim_wheel.py .whl/mujoco_mjx-3.17.0-py3-none-any.whl mujoco/mjx/test_data/
"""

from __future__ import annotations

import argparse
import os
import sys
import zipfile
from pathlib import Path


def slim(wheel: Path, prefixes: list[str]) -> tuple[int, int]:
    """Drop every member under `prefixes` from `wheel`, atomically. Returns (bytes before, after)."""
    if not all(p.endswith("/") for p in prefixes):
        raise ValueError(f"prefixes must name folders ending in '/': {prefixes}")
    prefixes = tuple(prefixes)  # str.startswith takes a tuple
    before = wheel.stat().st_size
    with zipfile.ZipFile(wheel) as source:
        names = source.namelist()
        dropped = {n for n in names if n.startswith(prefixes)}
        if not dropped:
            raise ValueError(f"{wheel.name} has nothing under {list(prefixes)} (already slimmed?)")
        record = next(n for n in names if n.endswith(".dist-info/RECORD"))
        tmp = wheel.with_name(wheel.name + ".tmp")  # beside it, so os.replace stays on one filesystem
        try:
            with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as out:
                for info in source.infolist():
                    if info.filename in dropped:
                        continue
                    data = source.read(info)
                    if info.filename == record:
                        lines = data.decode().splitlines()
                        data = ("\n".join(l for l in lines if not l.startswith(prefixes)) + "\n").encode()
                    out.writestr(info, data)
            os.replace(tmp, wheel)
        finally:
            tmp.unlink(missing_ok=True)
    return before, wheel.stat().st_size


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("wheel", type=Path)
    parser.add_argument("prefixes", nargs="+", help="folders inside the wheel to drop, each ending in '/'")
    args = parser.parse_args(argv)
    if not args.wheel.is_file():
        print(f"error: no wheel at {args.wheel}", file=sys.stderr)
        return 2
    try:
        before, after = slim(args.wheel, args.prefixes)
    except ValueError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    print(f"{args.wheel.name}: {before / 1e6:.2f} MB -> {after / 1e6:.2f} MB")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""`mujoco.mjx`, imported once without the notice it prints when the optional Warp backend is absent.

On import, mujoco-mjx tries `import warp`. When that fails it prints "Failed to import warp: ..." and
"Failed to import mujoco_warp: ..." on stdout. We run MJX's JAX backend only, so neither line says
anything about our runs, but both read like errors at the top of every command. Brax imports
`mujoco.mjx` as well, so the packages that use brax (`mjx_quad.ppo`) import this module first.
Any other output of the import passes through unchanged.
"""

from __future__ import annotations

import contextlib
import io
import sys

_WARP_NOTICES = ("Failed to import warp:", "Failed to import mujoco_warp:")


def _import_mjx_quietly():
    captured = io.StringIO()
    with contextlib.redirect_stdout(captured):
        from mujoco import mjx
    sys.stdout.writelines(line for line in captured.getvalue().splitlines(keepends=True) if not line.startswith(_WARP_NOTICES))
    return mjx


mjx = _import_mjx_quietly()

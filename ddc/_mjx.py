"""``mujoco.mjx``, imported without the lines mujoco-mjx 3.17 prints on stdout when its optional
Warp backend is not installed (``Failed to import warp: No module named 'warp'`` and the same for
``mujoco_warp``). ddc never uses that backend, and those lines landed in every CLI run's output and
in anything a user pipes from it. Any other output of the import is passed on, to stderr."""
from __future__ import annotations

import contextlib
import io
import sys

_WARP_LINES = ("Failed to import warp:", "Failed to import mujoco_warp:")


def _import_quietly():
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        from mujoco import mjx
    rest = [ln for ln in buf.getvalue().splitlines() if ln.strip() and not ln.startswith(_WARP_LINES)]
    if rest:
        print("\n".join(rest), file=sys.stderr)
    return mjx


mjx = _import_quietly()

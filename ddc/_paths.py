"""Filesystem locations. ``DDC_ASSETS`` overrides the asset folder (MJCF models, small data)."""
from __future__ import annotations

import os
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ASSETS = Path(os.environ.get("DDC_ASSETS", ROOT / "assets"))
SHARED = Path(os.environ.get("DDC_SHARED", ROOT.parent / "shared"))


def asset(*parts: str) -> Path:
    """Path of an asset, raising ``FileNotFoundError`` with the searched location if missing."""
    p = ASSETS.joinpath(*parts)
    if not p.exists():
        raise FileNotFoundError(f"asset {'/'.join(parts)!r} not found under {ASSETS} (set DDC_ASSETS to override)")
    return p


def git_commit() -> str | None:
    """The checkout's git commit, ``"<short hash>[-dirty]"`` (results name the code that produced
    them), or ``None`` outside a git checkout."""
    import subprocess

    if not (ROOT / ".git").exists():  # an installed copy: an enclosing repository would not be ddc's
        return None
    try:
        out = subprocess.run(["git", "describe", "--always", "--dirty", "--abbrev=7"], cwd=ROOT,
                             capture_output=True, text=True, timeout=10)
        return (out.stdout.strip() or None) if out.returncode == 0 else None
    except Exception:  # no git
        return None

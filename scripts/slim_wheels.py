"""Rewrite the mujoco wheel in ./.whl without ``mujoco/experimental`` (the Studio UI: dear_imgui,
implot; 15 MB of the 26.6 MB wheel), which neither MJX nor ddc imports, so that the repository
plus the wheels fit the device machine's 64 MiB carry limit. Idempotent; the RECORD lines of the
dropped files go too. Usage: ``python3 scripts/slim_wheels.py [.whl]`` after
``../shared/scripts/gpu-wheels.sh``."""
from __future__ import annotations

import sys
import zipfile
from pathlib import Path

DROP = "mujoco/experimental/"


def slim(wheel: Path) -> tuple[int, int]:
    before = wheel.stat().st_size
    with zipfile.ZipFile(wheel) as z:
        names = z.namelist()
        if not any(n.startswith(DROP) for n in names):
            return before, before
        tmp = wheel.with_suffix(".tmp")
        with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as out:
            for info in z.infolist():
                if info.filename.startswith(DROP):
                    continue
                data = z.read(info)
                if info.filename.endswith(".dist-info/RECORD"):
                    keep = [ln for ln in data.decode().splitlines() if not ln.startswith(DROP)]
                    data = ("\n".join(keep) + "\n").encode()
                out.writestr(info, data, compress_type=zipfile.ZIP_DEFLATED)
    tmp.replace(wheel)
    return before, wheel.stat().st_size


if __name__ == "__main__":
    d = Path(sys.argv[1] if len(sys.argv) > 1 else ".whl")
    wheels = sorted(d.glob("mujoco-*.whl"))
    if not wheels:
        sys.exit(f"no mujoco wheel in {d}/ (run ../shared/scripts/gpu-wheels.sh first)")
    for w in wheels:
        a, b = slim(w)
        print(f"{w.name}: {a / 2**20:.1f} -> {b / 2**20:.1f} MiB")

"""Importing ddc's MJX users prints nothing on stdout (mujoco-mjx 3.17 prints two lines there when its
optional Warp backend is missing; ``ddc._mjx`` keeps them out of CLI output and pipes)."""
import importlib.util
import subprocess
import sys

import pytest


@pytest.mark.skipif(importlib.util.find_spec("warp") is not None, reason="warp installed: mjx prints nothing anyway")
def test_importing_ddc_mjx_modules_keeps_stdout_clean():
    code = "import ddc.envs.base, ddc.gap.simulate; from mujoco import mjx; assert mjx.put_model"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout == "", out.stdout
    # the bare import does print them (so the check above can fail); once a release stops, ddc._mjx can go
    bare = subprocess.run([sys.executable, "-c", "from mujoco import mjx"], capture_output=True, text=True, timeout=300)
    if "Failed to import warp" not in bare.stdout:
        pytest.skip("this mujoco-mjx prints nothing on import: ddc._mjx is no longer needed")

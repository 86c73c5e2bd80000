"""scripts/slim_wheels.py: the device-carry helper drops only the Studio UI from the mujoco wheel."""
import importlib.util
import zipfile

from ddc._paths import ROOT


def _load():
    spec = importlib.util.spec_from_file_location("slim_wheels", ROOT / "scripts" / "slim_wheels.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_slim_drops_the_studio_ui_and_its_record_lines_and_keeps_the_rest(tmp_path):
    w = tmp_path / "mujoco-3.17.0-cp312-cp312-linux_x86_64.whl"
    record = ("mujoco/__init__.py,sha256=a,1\nmujoco/experimental/studio/x.so,sha256=b,2\n"
              "mujoco-3.17.0.dist-info/RECORD,,\n")
    with zipfile.ZipFile(w, "w") as z:
        z.writestr("mujoco/__init__.py", "x = 1\n")
        z.writestr("mujoco/experimental/studio/x.so", b"\0" * 100_000)
        z.writestr("mujoco/mjx/experimental_like.py", "keep\n")  # only the folder prefix is dropped
        z.writestr("mujoco-3.17.0.dist-info/RECORD", record)
    mod = _load()
    before, after = mod.slim(w)
    assert after < before
    with zipfile.ZipFile(w) as z:
        names = set(z.namelist())
        rec = z.read("mujoco-3.17.0.dist-info/RECORD").decode()
        assert z.read("mujoco/__init__.py") == b"x = 1\n"
    assert names == {"mujoco/__init__.py", "mujoco/mjx/experimental_like.py", "mujoco-3.17.0.dist-info/RECORD"}
    assert "experimental/studio" not in rec and "mujoco/__init__.py" in rec
    assert mod.slim(w) == (after, after)  # idempotent

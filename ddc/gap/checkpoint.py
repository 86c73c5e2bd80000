"""Resumable fits of one diagnosis: finished candidate fits in an ``.npz`` (no pickle).

A diagnosis against the full library is minutes of fitting on a small CPU (about ten on the RC car,
twenty-five on the quadruped). :class:`FitStore` keeps each finished fit (a single effect, a pair, a
regime-stability half) in one ``.npz`` written with :func:`ddc.nn.save` (atomically: temp file and
rename) as soon as the fit ends, so an interrupted diagnosis started again with the same inputs
recomputes only what had not finished.

The file is keyed by a fingerprint of everything the fits depend on: the model's compiled numbers
(``_model_key``), every log's arrays and names, the :class:`~ddc.gap.DiagnoseConfig` fields except
``progress`` and ``fit_workers`` (the answer does not depend on the thread count), the versions of
Python, NumPy, JAX and MuJoCo and the JAX backend, and the source of the ``ddc`` package (not the
host's name or the git commit, so a run may resume on another machine of the same software). A
checkpoint with another fingerprint is never read: the diagnosis starts afresh, says so in its
notes (naming what differs: the file keeps the fingerprint's parts), and overwrites the file. So a
checkpoint moves between machines only with the same software: one written under JAX 0.11 is not
resumed under JAX 0.10, whose fits can differ in the last digits.

``any_versions=True`` (``diagnose(..., resume_any_version=True)``, ``--resume-any-version``) relaxes
only that last part: a file whose stored parts differ from this run's in the library versions alone
(same model, logs, options and ddc source) is read. Its fits are marked with the versions they were
made under, in the file (``foreign``) and in the diagnosis' notes. Such fits are not bit for bit this
machine's: 52 spot fits made under JAX 0.11.2/Python 3.12 (an H200 host's Xeon) and JAX 0.10.2/Python
3.11 (a 2-core CPU box) took the same iterations, and their held-out window errors agreed within
2.7e-5 relative (median 6e-14), the parameters within 3e-3 (median 5e-13)
(``benchmarks/results/gap_checkpoint_versions/``). A file written before the parts were kept
(``7499731``) cannot be told apart by part and is never read across versions.

Every fit is deterministic given these inputs (fixed starts, fixed seeds), and everything that draws
from the diagnosis' shared random generator (the bootstrap intervals of the ranking) runs after the
fits, from the stored numbers. So a resumed diagnosis gives the same ``diagnosis.json`` as an
uninterrupted one, timings apart
(``tests/gap/test_diagnose.py::test_interrupted_diagnosis_resumes_to_the_same_answer``).
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import threading
from pathlib import Path

import numpy as np

__all__ = ["CHECKPOINT_NAME", "FitStore", "fingerprint_of", "fingerprint_parts", "mismatch"]

CHECKPOINT_NAME = "fits_checkpoint.npz"  # its name in a diagnosis' output folder (CLI, benchmark)

_FIT_TAG = "__FitResult__"


def _source_digest() -> str:
    """sha1 of the ``ddc`` package's Python source (a changed fit must not be resumed from old numbers)."""
    import ddc

    h = hashlib.sha1()
    root = Path(ddc.__file__).parent
    for p in sorted(root.rglob("*.py")):
        h.update(str(p.relative_to(root)).encode())
        h.update(p.read_bytes())
    return h.hexdigest()


def _log_digest(lg) -> str:
    h = hashlib.sha256()
    for a in (lg.time, lg.qpos, lg.qvel, lg.ctrl):
        a = np.ascontiguousarray(a, dtype=np.float64)
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    h.update(repr((lg.joints, lg.qpos_cols, lg.qvel_cols, lg.actuators, tuple(lg.qvel_estimated))).encode())
    return h.hexdigest()


def fingerprint_parts(model_key: str, logs, config: dict, versions: dict) -> dict:
    """What the fits depend on, as JSON: ``{"model", "logs" (one sha256 per :class:`~ddc.gap.Log`:
    its arrays and names), "config" (the fields, values as JSON), "versions", "source"}``.
    :func:`fingerprint_of` hashes it; :class:`FitStore` keeps it beside the fits, so that a checkpoint
    it refuses can be told apart by part (:func:`mismatch`)."""
    return {"model": model_key, "logs": [_log_digest(lg) for lg in logs],
            "config": json.loads(json.dumps(config, sort_keys=True, default=str)),
            "versions": json.loads(json.dumps(versions, sort_keys=True, default=str)), "source": _source_digest()}


def fingerprint_of(parts: dict) -> str:
    """sha256 of :func:`fingerprint_parts`' dict (keys sorted)."""
    return hashlib.sha256(json.dumps(parts, sort_keys=True).encode()).hexdigest()


def mismatch(stored: dict, here: dict, *, most: int = 4) -> str:
    """Which parts of two :func:`fingerprint_parts` dicts differ, in words, e.g. ``"jax 0.11.2 in the
    checkpoint, 0.10.2 here; option refine_starts (3 in the checkpoint, 1 here)"``; a part's differing
    fields are named up to ``most``. ``""`` where none differs."""
    def fields(a: dict, b: dict, say) -> list[str]:
        keys = sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))
        return [say(k, a.get(k), b.get(k)) for k in keys[:most]] + (
            [f"{len(keys) - most} more"] if len(keys) > most else [])

    why = []
    if stored.get("model") != here.get("model"):
        why.append("the model's numbers")
    la, lb = stored.get("logs") or [], here.get("logs") or []
    if len(la) != len(lb):
        why.append(f"the number of logs ({len(la)} in the checkpoint, {len(lb)} here)")
    elif bad := [str(i + 1) for i, (x, y) in enumerate(zip(la, lb)) if x != y]:
        why.append(f"the data of log{'s' if len(bad) > 1 else ''} {', '.join(bad)}")
    why += fields(stored.get("config") or {}, here.get("config") or {},
                  lambda k, x, y: f"option {k} ({json.dumps(x)} in the checkpoint, {json.dumps(y)} here)")
    why += fields(stored.get("versions") or {}, here.get("versions") or {},
                  lambda k, x, y: f"{k} {x} in the checkpoint, {y} here")
    if stored.get("source") != here.get("source"):
        why.append("the ddc source (another ddc version, or an edited checkout)")
    return "; ".join(why)


def _pack(v):
    """``v`` (FitResult, arrays, containers, scalars) as a tree :func:`ddc.nn.save` writes."""
    from ddc.gap.fit import FitResult

    if isinstance(v, FitResult):
        return {_FIT_TAG: {f.name: _pack(getattr(v, f.name)) for f in dataclasses.fields(v)}}
    if isinstance(v, dict):
        return {k: _pack(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return type(v)(_pack(x) for x in v)
    if isinstance(v, np.generic):
        return v.item()  # NumPy scalars come back as Python ones, as the fit returned them
    return v


def _unpack(v):
    from ddc.gap.fit import FitResult

    if isinstance(v, dict):
        if set(v) == {_FIT_TAG}:
            d = {k: _unpack(x) for k, x in v[_FIT_TAG].items()}
            d["effects"] = tuple(d["effects"])
            return FitResult(**d)
        return {k: _unpack(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return type(v)(_unpack(x) for x in v)
    return v


class FitStore:
    """Memo of finished fits, kept in ``path`` (``None``: no memo; ``memo`` just calls ``fn``).

    ``memo(key, fn)`` returns the stored value of ``key`` or computes ``fn()``, stores it and rewrites
    the file. Thread-safe: the candidate fits run in threads. ``resumed`` counts the values read
    back; ``note`` says what was done with an existing file (or is None). ``parts``
    (:func:`fingerprint_parts`, optional) is written beside the fits, so that a later run refused the
    file can say which input differs (another JAX on another machine, an option, a log).
    ``any_versions``: also read a file whose parts differ from ``parts`` in ``versions`` alone; its fits
    are listed in ``foreign`` (key → the versions they were made under, kept in the file's metadata
    when it is rewritten) and counted in ``resumed_foreign`` as they are read back.
    """

    def __init__(self, path, fingerprint: str, parts: dict | None = None, *, any_versions: bool = False):
        self.path = None if path is None else Path(path)
        self.fingerprint = fingerprint
        self.parts = parts
        self.items: dict = {}
        self.foreign: dict = {}  # key -> the library versions a fit read back was made under, where not these
        self.resumed = 0
        self.resumed_foreign = 0
        self.note = None
        self._lock = threading.Lock()
        if self.path is None or not self.path.exists():
            return
        from ddc import nn

        try:
            meta = nn.load_metadata(self.path) or {}
            stored = meta.get("parts")
            versions_only = bool(stored and parts) and all(
                stored.get(k) == parts.get(k) for k in set(stored) | set(parts) if k != "versions")
            if meta.get("fingerprint") == fingerprint or (any_versions and versions_only):
                self.items = dict(nn.load(self.path))
                self.foreign = {k: v for k, v in (meta.get("foreign") or {}).items() if k in self.items}
                if meta.get("fingerprint") != fingerprint:  # every fit of the file was made under those versions
                    self.foreign.update({k: stored["versions"] for k in self.items if k not in self.foreign})
                said = sorted({mismatch({"versions": v}, {"versions": (parts or {}).get("versions") or {}})
                               for v in self.foreign.values()})
                dropped = 0
                if self.foreign and not any_versions:  # a file an opted-in run rewrote: refit its foreign fits
                    dropped = len(self.foreign)
                    self.items = {k: v for k, v in self.items.items() if k not in self.foreign}
                    self.foreign = {}
                self.note = (f"resumed from checkpoint {self.path} ({len(self.items)} finished fit(s) of an "
                             f"interrupted run with the same inputs and options)")
                if self.foreign:
                    self.note += (f"; {len(self.foreign)} of them made under other library versions "
                                  f"({'; '.join(said)}), read because resume_any_version is on: they agree with "
                                  f"this machine's fits closely, not bit for bit")
                if dropped:
                    self.note += (f"; {dropped} fit(s) there made under other library versions ({'; '.join(said)}) "
                                  f"were not read (resume_any_version is off) and are refitted")
            else:
                why = mismatch(stored, parts) if stored and parts else ""
                hint = ("; only the library versions differ: resume_any_version=True (--resume-any-version) "
                        "would read it" if versions_only else "")
                self.note = (f"checkpoint {self.path} is from another diagnosis ("
                             f"{why or 'model, logs, options or ddc version differ'}): not used; started afresh "
                             f"and overwrote it{hint}")
        except (ValueError, OSError, KeyError) as e:  # truncated by hand, not an npz...: recompute
            self.note = f"checkpoint {self.path} could not be read ({e}): started afresh and overwrote it"

    def memo(self, key: str, fn):
        if self.path is None:
            return fn()
        with self._lock:
            if key in self.items:
                self.resumed += 1
                self.resumed_foreign += key in self.foreign
                return _unpack(self.items[key])
        value = fn()
        with self._lock:
            from ddc import nn

            self.items[key] = _pack(value)
            meta = {"fingerprint": self.fingerprint, "format": "ddc.gap.fits/1", "keys": sorted(self.items)}
            meta |= {"parts": self.parts} if self.parts else {}
            meta |= {"foreign": self.foreign} if self.foreign else {}  # the file is now this run's: keep who made what
            nn.save(self.path, self.items, metadata=meta)
        return value

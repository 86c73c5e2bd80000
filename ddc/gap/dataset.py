r"""Logs → aligned arrays, output dimensions, normalization, windows and time-block splits.

Output dimensions are the measured ``qpos`` coordinates then the ``qvel`` coordinates (logged or
estimated) — the union over logs; a log that lacks one has ``mask = 0`` there. Each is
normalized by its signal scale :math:`\sigma_d` = std over all logs, floored at
``max(10·noise_d, 1e-6)`` so a joint that barely moves does not dominate.

Windows tile every log with stride ``W`` (non-overlapping, start ``k``, targets ``k+1..k+W``).
Consecutive windows form *time blocks* (about 10 per log, at least 3 windows each); whole blocks
are assigned to train or held-out (``heldout_fraction``, evenly spread), so no window straddles
the split. Detected events (brief pushes) alternate held-out / train, the first one held out, so
that the held-out score sees events and persistent effects can still be learnt from the others;
every block an event overlaps goes to that event's side. (Alternating *blocks* instead split a
push that straddles a block boundary: cartpole-7-002's push sat 0.04 s in a held-out block and
0.36 s in the next, forced-train block, so its fitted pulses were scored on held-out windows the
push barely touched: -0.9 % shrink, answer "none".)
"""
from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from ddc.gap.logs import model_joint_info, noise_std
from ddc.gap.simulate import Windows, make_windows

__all__ = ["Dataset", "build_dataset", "assign_split"]


@dataclass
class Dataset:
    logs: list
    dims: list  # output names "qpos:<joint>" / "qvel:<joint>" (":k" for multi-coordinate joints)
    out_qpos: np.ndarray  # model qpos addresses [nyq]
    out_qvel: np.ndarray  # model dof addresses [nyv]
    qpos: list  # per log [T, nq] full state (unmeasured coordinates filled, see meas_q)
    qvel: list  # per log [T, nv]
    ctrl: list  # per log [T, nu]
    tglob: list  # per log [T] global time
    y: list  # per log [T, ny]
    mask: list  # per log [T, ny]
    meas_q: list  # per log [nq] bool: coordinate measured
    meas_v: list  # per log [nv] bool
    sig: np.ndarray  # [ny]
    noise: np.ndarray  # [ny] white-noise std estimate
    dt: float
    W: int
    win_log: np.ndarray = field(default=None)  # [Nw]
    win_start: np.ndarray = field(default=None)  # [Nw]
    win_block: np.ndarray = field(default=None)  # [Nw]
    blocks: list = field(default_factory=list)  # dicts {log, t_start, t_end, windows}
    notes: list = field(default_factory=list)
    # per log [T, ny] or None: added to the windows' targets (``windows(offset=True)``); the nominal
    # model's own discretization error, so that a fit compares its predictions with what the model
    # at a converged step would have to match (``DiagnoseConfig.numerics_correct``)
    y_offset: list | None = None

    @property
    def ny(self) -> int:
        return len(self.dims)

    @property
    def n_windows(self) -> int:
        return len(self.win_log)

    def windows(self, idx, Ph: int, W: int | None = None, Hb: int = 0, offset: bool = True) -> Windows:
        """Windows of global indices ``idx`` (``W`` defaults to the dataset's; ``Hb``: play history).
        ``offset``: targets ``y + y_offset`` when the dataset has offsets (else the logged ``y``)."""
        W = self.W if W is None else W
        if offset and self.y_offset is not None and W != self.W:
            raise ValueError(f"target offsets are defined on the dataset's windows (W={self.W}), not W={W}")
        idx = np.asarray(idx, int)
        parts = []
        for li in np.unique(self.win_log[idx]):
            sel = idx[self.win_log[idx] == li]
            y = self.y[li] if not offset or self.y_offset is None else self.y[li] + self.y_offset[li]
            parts.append((sel, make_windows(self.qpos[li], self.qvel[li], self.ctrl[li], self.tglob[li], y,
                                            self.mask[li], self.win_start[sel], W, Ph, Hb)))
        if not parts:
            raise ValueError("no windows selected")
        order = np.concatenate([p[0] for p in parts])
        w = Windows.concat([p[1] for p in parts])
        pos = {int(g): i for i, g in enumerate(order)}
        return w.take(np.array([pos[int(g)] for g in idx]))

    def set_window_offsets(self, D: np.ndarray) -> None:
        """Store ``D [n_windows, W, ny]`` (one per window, in global window order) as ``y_offset``:
        window ``g``'s targets ``k+1..k+W`` become ``y + D[g]``. The windows tile each log without
        overlap, so every sample takes at most one window's offset; one-step windows
        (:meth:`steps`) keep the logged ``y``."""
        D = np.asarray(D, float)
        if D.shape != (self.n_windows, self.W, self.ny):
            raise ValueError(f"offsets must be [n_windows, W, ny] = {(self.n_windows, self.W, self.ny)}, got {D.shape}")
        off = [np.zeros_like(y, dtype=float) for y in self.y]
        for g in range(self.n_windows):
            k = int(self.win_start[g])
            off[int(self.win_log[g])][k + 1:k + 1 + self.W] = D[g]
        self.y_offset = off

    def steps(self, li: int, Ph: int, Hb: int = 0) -> Windows:
        """One-step windows at every step ``0..T-2`` of log ``li``."""
        T = self.qpos[li].shape[0]
        return make_windows(self.qpos[li], self.qvel[li], self.ctrl[li], self.tglob[li], self.y[li], self.mask[li],
                            np.arange(T - 1), 1, Ph, Hb)


def build_dataset(m: mujoco.MjModel, logs: list, *, window_s: float = 0.3, min_W: int = 4, max_W: int = 64,
                  blocks_per_log: int = 10) -> Dataset:
    """Align logs with the model and tile them into windows and blocks (see module docstring)."""
    if not logs:
        raise ValueError("diagnose needs at least one log")
    dts = [lg.dt for lg in logs]
    dt = float(dts[0])
    for lg in logs[1:]:
        if abs(lg.dt - dt) > 1e-6 * dt:
            raise ValueError(f"logs have different sampling periods: {logs[0].name!r} {dt:.6g} s, {lg.name!r} "
                             f"{lg.dt:.6g} s; resample them to one rate")
    jinfo = model_joint_info(m)
    dims, out_q, out_v = [], [], []
    qcols = []
    vcols = []
    for lg in logs:
        for c in lg.qpos_cols:
            if c not in qcols:
                qcols.append(c)
        for c in lg.qvel_cols:
            if c not in vcols:
                vcols.append(c)
    order = {n: i for i, n in enumerate(jinfo)}
    qcols.sort(key=lambda c: (order[c[0]], c[1]))
    vcols.sort(key=lambda c: (order[c[0]], c[1]))
    for j, k in qcols:
        t, qa, da, nqj, nvj, _, _ = jinfo[j]
        dims.append(f"qpos:{j}" + (f":{k}" if nqj > 1 else ""))
        out_q.append(qa + k)
    for j, k in vcols:
        t, qa, da, nqj, nvj, _, _ = jinfo[j]
        dims.append(f"qvel:{j}" + (f":{k}" if nvj > 1 else ""))
        out_v.append(da + k)
    ny = len(dims)
    W = int(np.clip(round(window_s / dt), min_W, max_W))
    ds = Dataset(logs=list(logs), dims=dims, out_qpos=np.asarray(out_q, int), out_qvel=np.asarray(out_v, int),
                 qpos=[], qvel=[], ctrl=[], tglob=[], y=[], mask=[], meas_q=[], meas_v=[], sig=np.ones(ny),
                 noise=np.zeros(ny), dt=dt, W=W)
    offset = 0.0
    for lg in logs:
        T = lg.T
        Q = np.tile(m.qpos0, (T, 1)).astype(float)
        V = np.zeros((T, m.nv))
        mq = np.zeros(m.nq, bool)
        mv = np.zeros(m.nv, bool)
        Y = np.zeros((T, ny))
        M = np.zeros((T, ny))
        for ci, c in enumerate(lg.qpos_cols):
            qa = jinfo[c[0]][1] + c[1]
            Q[:, qa] = lg.qpos[:, ci]
            mq[qa] = True
            o = qcols.index(c)
            Y[:, o], M[:, o] = lg.qpos[:, ci], 1.0
        for ci, c in enumerate(lg.qvel_cols):
            da = jinfo[c[0]][2] + c[1]
            V[:, da] = lg.qvel[:, ci]
            mv[da] = True
            o = len(qcols) + vcols.index(c)
            Y[:, o], M[:, o] = lg.qvel[:, ci], 1.0
        ds.qpos.append(Q)
        ds.qvel.append(V)
        ds.ctrl.append(np.asarray(lg.ctrl, float))
        ds.tglob.append(lg.time - lg.time[0] + offset)
        ds.y.append(Y)
        ds.mask.append(M)
        ds.meas_q.append(mq)
        ds.meas_v.append(mv)
        offset += lg.duration + 10.0  # logs are separated on the global time axis (pulses never span two)
    Yall = np.concatenate(ds.y, 0)
    Mall = np.concatenate(ds.mask, 0)
    noise = np.zeros(ny)
    sig = np.ones(ny)
    for d in range(ny):
        vals = Yall[Mall[:, d] > 0, d]
        nz = [noise_std(yy[mm[:, d] > 0, d])[0] for yy, mm in zip(ds.y, ds.mask) if (mm[:, d] > 0).sum() > 8]
        noise[d] = float(np.median(nz)) if nz else 0.0
        sig[d] = max(float(np.std(vals)) if vals.size else 1.0, 10 * noise[d], 1e-6)
    ds.sig, ds.noise = sig, noise
    # windows and blocks
    wl, ws, wb, blocks = [], [], [], []
    for li, lg in enumerate(logs):
        T = lg.T
        starts = np.arange(0, T - 1 - W + 1, W)
        if len(starts) < 3:
            raise ValueError(f"log {lg.name!r} is too short: {T} samples give {len(starts)} windows of {W} steps "
                             f"({W * dt:.3g} s); need at least 3")
        nb = int(max(1, min(blocks_per_log, len(starts) // 3)))
        edges = np.linspace(0, len(starts), nb + 1).round().astype(int)
        for b in range(nb):
            ids = list(range(len(wl) + edges[b], len(wl) + edges[b + 1]))
            blocks.append({"log": lg.name, "log_index": li, "windows": ids,
                           "t_start": float(lg.time[starts[edges[b]]]),
                           "t_end": float(lg.time[min(starts[edges[b + 1] - 1] + W, T - 1)])})
        for k, s in enumerate(starts):
            wb.append(len(blocks) - nb + int(np.searchsorted(edges, k, side="right") - 1))
        wl.extend([li] * len(starts))
        ws.extend(starts.tolist())
    ds.win_log, ds.win_start, ds.win_block = np.asarray(wl, int), np.asarray(ws, int), np.asarray(wb, int)
    ds.blocks = blocks
    return ds


def assign_split(ds: Dataset, heldout_fraction: float = 0.3, event_blocks=()) -> tuple[np.ndarray, np.ndarray]:
    """Split blocks into (train_windows, heldout_windows) global window indices; marks ``ds.blocks``.

    ``event_blocks``: per detected event in time order, the blocks it overlaps (an iterable of
    ints, or a single int). Event ``k`` sends all its blocks held-out for even ``k``, to train for
    odd ``k``; a block two events share keeps the side of the first."""
    nb = len(ds.blocks)
    if nb < 2:
        raise ValueError("need at least 2 time blocks to hold one out; give longer logs or a shorter window")
    side: dict[int, bool] = {}  # block -> held out
    for k, blks in enumerate(event_blocks):
        for b in sorted({int(blks)} if np.isscalar(blks) else {int(x) for x in blks}):
            if not 0 <= b < nb:
                raise ValueError(f"event {k} names block {b}; the dataset has {nb} blocks")
            side.setdefault(b, k % 2 == 0)
    held = {b for b, h in side.items() if h}
    train_forced = {b for b, h in side.items() if not h}
    n_held = max(1, int(round(heldout_fraction * nb)))
    free = [b for b in range(nb) if b not in held and b not in train_forced]
    need = max(0, n_held - len(held))
    if need and free:
        pick = np.linspace(0, len(free) - 1, need + 2)[1:-1] if need < len(free) else np.arange(len(free))
        for i in np.unique(np.round(pick).astype(int)):
            held.add(free[i])
    if len(held) >= nb:  # keep at least one training block
        held.discard(max(held))
    for b, blk in enumerate(ds.blocks):
        blk["split"] = "heldout" if b in held else "train"
        blk["has_event"] = b in side
    ho = np.array([w for b in sorted(held) for w in ds.blocks[b]["windows"]], int)
    tr = np.array([w for b in range(nb) if b not in held for w in ds.blocks[b]["windows"]], int)
    return tr, ho

"""One-step transitions (x, u, previous commands, kappa) -> x' read back from recorded runs.

Sources: the ``log.csv`` of any fepilot loop (experiments, ``fepilot serve``, ``fepilot ros``)
and fepilot's MCAP files. A transition joins two consecutive control steps k, k+1 whose poses
are both known; steps across a gap (a missing step, a new episode, a halt row, an unknown pose)
start a new segment (the previous commands are taken within the segment, zeros before its
start: the robot at rest). ``kappa`` is the road curvature the pose source reported (the simulator's
``curvature`` column; 0 where the log has none, as on a real robot with Duckietown's lane
filter).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from fepilot.recording.csvlog import read_log
from fepilot.recording.mcap import TOPICS, read_messages

__all__ = ["Transitions", "read_transitions"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Transitions:
    """T transitions, in recording order.

    Attributes
    ----------
    x, x_next : array (T, 2)
        Lane poses (d, phi) at steps k and k+1 (m, rad).
    u : array (T, 2)
        Commands (v, omega) of step k (m/s, rad/s).
    u_hist : array (T, H, 2)
        The commands of steps k-1, k-2, ..., k-H (zeros before the segment's start).
    kappa : array (T,)
        Road curvature at step k (1/m; 0 when unknown).
    dt : float
        The median control period of the source, s.
    """

    x: FloatArray
    u: FloatArray
    u_hist: FloatArray
    kappa: FloatArray
    x_next: FloatArray
    dt: float

    def __len__(self) -> int:
        return int(self.x.shape[0])

    @staticmethod
    def concatenate(parts: Sequence[Transitions]) -> Transitions:
        """All transitions of several sources (their periods must agree within 1 %)."""
        if not parts:
            raise ValueError("no transitions")
        dts = np.array([p.dt for p in parts if len(p)])
        if dts.size and np.ptp(dts) > 0.01 * dts.max():
            raise ValueError(f"the logs have different control periods: {sorted(set(dts))} s")
        x, u, u_hist, kappa, x_next = (np.concatenate([getattr(p, f) for p in parts])
                                       for f in ("x", "u", "u_hist", "kappa", "x_next"))
        return Transitions(x, u, u_hist, kappa, x_next,
                           dt=float(np.median(dts)) if dts.size else math.nan)


def _pairs(time: FloatArray, d: FloatArray, phi: FloatArray, v: FloatArray, w: FloatArray,
           kappa: FloatArray, ok: NDArray[np.bool_], history: int) -> Transitions:
    """Transitions between consecutive rows with a regular period and usable poses."""
    dt_all = np.diff(time)
    dt = float(np.median(dt_all)) if dt_all.size else math.nan
    finite = ok & np.isfinite(d) & np.isfinite(phi) & np.isfinite(v) & np.isfinite(w)
    regular = np.abs(dt_all - dt) <= 0.25 * dt if dt_all.size else np.zeros(0, bool)
    k = np.flatnonzero(finite[:-1] & finite[1:] & regular)  # transitions k -> k+1
    segment = np.concatenate([[0], np.cumsum(~regular)])  # a new segment after each gap
    x = np.c_[d, phi]
    u = np.nan_to_num(np.c_[v, w])
    j = k[:, None] - 1 - np.arange(history)[None, :]  # (T, H): steps k-1 .. k-H
    same = (j >= 0) & (segment[np.maximum(j, 0)] == segment[k][:, None])
    u_hist = np.where(same[..., None], u[np.maximum(j, 0)], 0.0)
    return Transitions(x[k], u[k], u_hist, np.nan_to_num(kappa[k]), x[k + 1], dt)


def _from_csv(path: Path, history: int) -> Transitions:
    cols = read_log(path)
    for need in ("time", "d", "phi", "chosen_v", "chosen_omega"):
        if need not in cols:
            raise ValueError(f"{path}: not a fepilot log.csv (no column {need!r})")
    n = len(cols["time"])
    ok = np.ones(n, dtype=bool)
    if "known" in cols:
        ok &= cols["known"] == 1
    if "halt" in cols:
        ok &= cols["halt"] != 1
    kappa = cols.get("curvature", np.zeros(n))
    time = cols["time"].astype(np.float64)
    if "episode" in cols:  # a reset starts a new segment: make the gap irregular
        time = time + 1e6 * np.nan_to_num(cols["episode"])
    return _pairs(time, cols["d"], cols["phi"], cols["chosen_v"], cols["chosen_omega"],
                  np.asarray(kappa, dtype=np.float64), ok, history)


def _from_mcap(path: Path, history: int) -> Transitions:
    """Per command, the lane pose received last before it (the pose that step used)."""
    pose = (math.nan, math.nan)
    rows: list[tuple[float, float, float, float, float]] = []
    for m in read_messages(path):
        if m.topic == TOPICS["lane_pose"]:
            d, phi = m.data.get("d"), m.data.get("phi")
            pose = (math.nan if d is None else float(d), math.nan if phi is None else float(phi))
        elif m.topic == TOPICS["command"]:
            v, w = m.data.get("v"), m.data.get("omega")
            rows.append((m.log_time_ns * 1e-9, *pose, math.nan if v is None else float(v),
                         math.nan if w is None else float(w)))
    if not rows:
        raise ValueError(f"{path}: no {TOPICS['command']} messages (not a fepilot MCAP run?)")
    a = np.array(rows)
    n = len(a)
    return _pairs(a[:, 0], a[:, 1], a[:, 2], a[:, 3], a[:, 4], np.zeros(n), np.ones(n, bool),
                  history)


def read_transitions(paths: Iterable[str | Path], history: int = 8) -> Transitions:
    """The transitions of every recorded run in ``paths`` (``.csv`` or ``.mcap``), with the
    ``history`` previous commands of each.

    Raises
    ------
    FileNotFoundError
        For a missing file.
    ValueError
        For a file that is not a fepilot log, or when no transition could be formed.
    """
    parts = []
    for p in map(Path, paths):
        if not p.is_file():
            raise FileNotFoundError(f"log not found: {p}")
        suffix = p.suffix.lower()
        if suffix == ".csv":
            parts.append(_from_csv(p, history))
        elif suffix == ".mcap":
            parts.append(_from_mcap(p, history))
        else:
            raise ValueError(f"{p}: expected a log.csv or an .mcap file")
    out = Transitions.concatenate(parts)
    if len(out) == 0:
        raise ValueError("the logs hold no usable transition (two consecutive known poses)")
    return out

"""Figures of a run: (d, phi) against time, the trajectory on the map, the full-lap snapshots.

All functions draw with matplotlib's non-interactive Agg backend and write PNG files.
Preferences keep one colour everywhere (``PREF_COLORS``).
"""

from __future__ import annotations

import math
from itertools import pairwise
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes
from matplotlib.collections import LineCollection, PolyCollection
from matplotlib.lines import Line2D
from matplotlib.patches import FancyArrow, Patch, Polygon
from numpy.typing import NDArray

from fepilot.experiments.runner import RunResult
from fepilot.human.scripted import Snapshot
from fepilot.rover.preferences import Preference
from fepilot.sim.track import Track

PREF_COLORS: dict[str, str] = {
    "F": "#2ca02c", "L": "#1f77b4", "R": "#ff7f0e", "S": "#d62728", "none": "#9e9e9e",
}
ROAD_COLOR = "#3a3a3a"
LINE_COLORS = {"white": "#f4f4f4", "yellow": "#f2c200"}
#: Duckiebot footprint (length, width), m.
ROBOT_SIZE = (0.18, 0.13)


def _label(symbol: str) -> str:
    return Preference(symbol).label


def _runs(values: NDArray[Any]) -> list[tuple[int, int, str]]:
    """Maximal runs [i, j) of equal values."""
    if len(values) == 0:
        return []
    cut = np.flatnonzero(values[1:] != values[:-1]) + 1
    edges = np.concatenate([[0], cut, [len(values)]])
    return [(int(a), int(b), str(values[a])) for a, b in pairwise(edges)]


def _pref_handles(prefs: NDArray[Any]) -> list[Patch]:
    present = [p.value for p in Preference if p.value in set(prefs.tolist())]
    return [Patch(facecolor=PREF_COLORS[p], alpha=0.35, label=_label(p)) for p in present]


def shade_preferences(ax: Axes, time: NDArray[np.float64], prefs: NDArray[Any], dt: float) -> None:
    """Colour the background of ``ax`` by the preference in force."""
    for a, b, p in _runs(prefs):
        ax.axvspan(time[a], time[b - 1] + dt, color=PREF_COLORS[p], alpha=0.18, lw=0)


def plot_timeseries(result: RunResult, path: str | Path) -> Path:
    """d and phi against time, background coloured by preference (like the paper's Fig. exp2)."""
    a = result.arrays
    t, dt = a["time"], result.controller.params.dt
    half = 0.5 * result.track.lane_width
    fig, (ax_d, ax_p) = plt.subplots(2, 1, figsize=(10, 6), sharex=True,
                                     constrained_layout=True)
    for ax in (ax_d, ax_p):
        shade_preferences(ax, t, a["preference"], dt)
        ax.grid(True, alpha=0.3)
    ax_d.plot(t, a["d"], color="0.45", lw=0.9, label="d seen by the controller")
    ax_d.plot(t, a["d_true"], color="k", lw=1.6, label="d (ground truth)")
    for s in (-half, half):
        ax_d.axhline(s, color="#c0392b", ls="--", lw=1.0)
    ax_d.axhline(0.0, color="0.3", lw=0.6)
    ax_d.set_ylabel("lateral deviation d [m]")
    lim = max(half * 1.25, float(np.nanmax(np.abs(a["d_true"]))) * 1.1)
    ax_d.set_ylim(-lim, lim)
    ax_p.plot(t, a["phi"], color="0.45", lw=0.9, label="phi seen by the controller")
    ax_p.plot(t, a["phi_true"], color="k", lw=1.6, label="phi (ground truth)")
    ax_p.axhline(0.0, color="0.3", lw=0.6)
    ax_p.set_ylabel("heading error phi [rad]")
    ax_p.set_xlabel("time [s]")
    ax_p.set_xlim(t[0], t[-1] + dt)
    lines = [Line2D([], [], color="k", lw=1.6, label="ground truth"),
             Line2D([], [], color="0.45", lw=0.9, label="seen by the controller"),
             Line2D([], [], color="#c0392b", ls="--", lw=1.0, label="lane edge (|d| = 0.105 m)")]
    fig.legend(handles=_pref_handles(a["preference"]) + lines, loc="outside upper center",
               ncol=7, frameon=False, fontsize=9)
    title = "Straight lane" if result.kind == "straight" else "Full lap"
    m_d, s_d = float(np.mean(a["d"])), float(np.std(a["d"]))
    m_p, s_p = float(np.mean(a["phi"])), float(np.std(a["phi"]))
    ax_d.set_title(f"{title}: d = {m_d:+.4f} ± {s_d:.4f} m, phi = {m_p:+.4f} ± {s_p:.4f} rad "
                   f"(seed {result.seed}, cost reading '{result.controller.params.expectation}')",
                   fontsize=10)
    return _save(fig, path)


def draw_track(ax: Axes, track: Track, margin: float = 0.06) -> None:
    """The road surface and its painted markings, in world metres."""
    xmin, ymin, xmax, ymax = track.bounds()
    ax.add_patch(Polygon([(xmin - margin, ymin - margin), (xmax + margin, ymin - margin),
                          (xmax + margin, ymax + margin), (xmin - margin, ymax + margin)],
                         closed=True, facecolor=ROAD_COLOR, edgecolor="none", zorder=0))
    marks = track.markings()
    colors = [LINE_COLORS[m.color] for m in marks]
    ax.add_collection(PolyCollection([m.polygon for m in marks], facecolors=colors,
                                     edgecolors=colors, linewidths=0.4, zorder=1))
    ax.set_facecolor("#cfcfcf")  # the floor beyond the mat


def _colored_path(ax: Axes, xy: NDArray[np.float64], prefs: NDArray[Any], lw: float = 2.2,
                  zorder: int = 3) -> None:
    seg = np.stack([xy[:-1], xy[1:]], axis=1)
    colors = [PREF_COLORS[str(p)] for p in prefs[: len(seg)]]
    ax.add_collection(LineCollection(seg, colors=colors, linewidths=lw, zorder=zorder,
                                     capstyle="round"))


def _fine_prefs(result: RunResult) -> NDArray[Any]:
    n_sub = result.testbed.vehicle.n_sub
    return np.repeat(result.arrays["preference"], n_sub)


def plot_trajectory(result: RunResult, path: str | Path) -> Path:
    """The driven path on the map, coloured by the preference in force."""
    track = result.track
    xy = result.path[:, :2]
    straight = not track.closed
    xmin, ymin, xmax, ymax = track.bounds()
    if straight:
        xmax = min(xmax, float(xy[:, 0].max()) + 0.5)
        fig, ax = plt.subplots(figsize=(12, 3.6), constrained_layout=True)
    else:
        fig, ax = plt.subplots(figsize=(9, 7.2), constrained_layout=True)
    draw_track(ax, track)
    _colored_path(ax, xy, _fine_prefs(result))
    arr = result.arrays
    for i, _, p in _runs(arr["preference"]):  # mark where each non-Forward period begins:
        if p != "F":  # the robot may stand still through it
            ax.plot([arr["x"][i]], [arr["y"][i]], "o", ms=7, color=PREF_COLORS[p], mec="k",
                    zorder=4)
    x0, y0 = result.path[0, :2]
    ax.plot([x0], [y0], "o", color="w", mec="k", ms=8, zorder=4)
    ax.annotate("start", (x0, y0), textcoords="offset points", xytext=(6, 8), color="w",
                fontsize=9, zorder=5)
    ax.set_xlim(xmin - 0.08, xmax + 0.08)
    ax.set_ylim(ymin - 0.08, ymax + 0.08)
    if straight:
        ax.set_aspect("auto")
        ax.set_title("Trajectory on the straight road (lateral axis stretched)", fontsize=11)
    else:
        ax.set_aspect("equal")
        xy = result.path[:, :2]
        driven = float(np.sum(np.hypot(*np.diff(xy, axis=0).T)))  # path length, as distance_m
        ax.set_title(f"Trajectory on the loop ({track.geometry.outer_size[0]:.2f} m x "
                     f"{track.geometry.outer_size[1]:.2f} m), {driven:.1f}"
                     f" m driven in {result.duration:.0f} s", fontsize=11)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    handles = [Line2D([], [], color=PREF_COLORS[p], lw=3, marker="o" if p != "F" else None,
                      mec="k", label=_label(p))
               for p in [q.value for q in Preference] if p in set(result.arrays["preference"])]
    ax.legend(handles=handles, loc="upper right", framealpha=0.9, fontsize=9,
              title="preference", title_fontsize=9)
    return _save(fig, path)


def pick_snapshots(result: RunResult, snapshots: tuple[Snapshot, ...]) -> list[int]:
    """The step index of each snapshot: nearest its time among steps meeting its conditions."""
    a = result.arrays
    out = []
    for sn in snapshots:
        ok = np.ones(len(result), dtype=bool)
        if sn.preference is not None:
            ok &= a["preference"] == sn.preference.value
        if sn.segment is not None:
            ok &= a["segment"] == sn.segment
        cand = np.flatnonzero(ok) if ok.any() else np.arange(len(result))
        out.append(int(cand[np.argmin(np.abs(a["time"][cand] - sn.t))]))
    return out


def _unicycle(pose: NDArray[np.float64], v: float, omega: float, horizon: float,
              n: int = 30) -> NDArray[np.float64]:
    t = np.linspace(0.0, horizon, n)
    th = pose[2] + omega * t
    if abs(omega) < 1e-9:
        return np.stack([pose[0] + v * t * math.cos(pose[2]),
                         pose[1] + v * t * math.sin(pose[2])], -1)
    return np.stack([pose[0] + v / omega * (np.sin(th) - math.sin(pose[2])),
                     pose[1] - v / omega * (np.cos(th) - math.cos(pose[2]))], -1)


def _robot(ax: Axes, pose: NDArray[np.float64], color: str) -> None:
    L, W = ROBOT_SIZE
    c, s = math.cos(pose[2]), math.sin(pose[2])
    body = np.array([[-0.6 * L, -W / 2], [0.4 * L, -W / 2], [0.4 * L, W / 2], [-0.6 * L, W / 2]])
    rot = body @ np.array([[c, s], [-s, c]]) + pose[:2]
    ax.add_patch(Polygon(rot, closed=True, facecolor=color, edgecolor="k", lw=1.2, zorder=6,
                         alpha=0.95))
    ax.add_patch(FancyArrow(pose[0], pose[1], 0.09 * c, 0.09 * s, width=0.012, head_width=0.04,
                            head_length=0.03, color="k", zorder=7))


def plot_snapshots(result: RunResult, snapshots: tuple[Snapshot, ...], path: str | Path,
                   window: float = 0.9, horizon: float = 1.5) -> Path:
    """The paper's full-lap figure: for each snapshot, the robot on the map with the motion its
    preference asks for and the motion it chose, and pi*(u|x) over the action grid."""
    a, ctrl = result.arrays, result.controller
    steps = pick_snapshots(result, snapshots)
    n = len(steps)
    fig, axes = plt.subplots(2, n, figsize=(5.0 * n, 10.0), squeeze=False,
                             gridspec_kw={"height_ratios": [1.3, 1.0]}, constrained_layout=True)
    fine_prefs = _fine_prefs(result)
    n_sub = result.testbed.vehicle.n_sub
    for col, (k, sn) in enumerate(zip(steps, snapshots, strict=True)):
        ax, axp = axes[0, col], axes[1, col]
        pref = str(a["preference"][k])
        pose = np.array([a["x"][k], a["y"][k], a["theta"][k]])
        draw_track(ax, result.track)
        lo, hi = max(0, (k - 15) * n_sub), min(len(result.path), (k + 15) * n_sub + 1)
        _colored_path(ax, result.path[lo: k * n_sub + 1, :2], fine_prefs[lo:], lw=3)
        ax.plot(result.path[k * n_sub: hi, 0], result.path[k * n_sub: hi, 1], color="#7fd3ff",
                lw=1.2, ls=":", zorder=3)
        u_ref, chosen = ctrl.u_ref(pref), (float(a["chosen_v"][k]), float(a["chosen_omega"][k]))
        want = _unicycle(pose, float(u_ref[0]), float(u_ref[1]), horizon)
        did = _unicycle(pose, chosen[0], chosen[1], horizon)
        ax.plot(want[:, 0], want[:, 1], color=PREF_COLORS[pref], lw=2.5, ls="--", zorder=5)
        ax.plot(did[:, 0], did[:, 1], color="#e84393", lw=2.5, zorder=5)
        _robot(ax, pose, PREF_COLORS[pref])
        ax.set_xlim(pose[0] - window / 2, pose[0] + window / 2)
        ax.set_ylim(pose[1] - window / 2, pose[1] + window / 2)
        ax.set_aspect("equal")
        ax.set_xticks([])
        ax.set_yticks([])
        ax.set_title(f"t = {a['time'][k]:.1f} s: {sn.label or _label(pref)}\n"
                     f"preference {_label(pref)}, on a {a['segment'][k]}, "
                     f"d = {a['d_true'][k]:+.3f} m", fontsize=10)
        ax.legend(handles=[
            Line2D([], [], color=PREF_COLORS[pref], lw=2.5, ls="--",
                   label=f"u_ref ({u_ref[0]:.2f} m/s, {u_ref[1]:+.2f} rad/s)"),
            Line2D([], [], color="#e84393", lw=2.5,
                   label=f"chosen ({chosen[0]:.2f} m/s, {chosen[1]:+.2f} rad/s)"),
            Line2D([], [], color="#7fd3ff", lw=1.5, ls=":", label="path actually driven next"),
        ], loc="upper center", bbox_to_anchor=(0.5, -0.01), fontsize=8, frameon=False,
            title=f"motion over the next {horizon:.1f} s", title_fontsize=8)
        _policy_panel(axp, result, k, pref, u_ref, chosen)
    return _save(fig, path)


def _policy_panel(ax: Axes, result: RunResult, k: int, pref: str, u_ref: NDArray[np.float64],
                  chosen: tuple[float, float]) -> None:
    a, ctrl = result.arrays, result.controller
    pol = ctrl.policy([float(a["d"][k]), float(a["phi"][k])], pref)
    acts, probs = pol.actions, pol.probs
    sc = ax.scatter(acts[:, 1], acts[:, 0], c=probs, cmap="viridis", s=70, marker="s",
                    vmin=0.0, vmax=max(float(probs.max()), 1e-12), edgecolors="none")
    ax.scatter([u_ref[1]], [u_ref[0]], marker="*", s=380, facecolor=PREF_COLORS[pref],
               edgecolor="k", lw=1.2, zorder=5, label="u_ref (preference)")
    ax.scatter([chosen[1]], [chosen[0]], marker="o", s=170, facecolor="none",
               edgecolor="#e84393", lw=2.5, zorder=6, label="chosen action")
    p = ctrl.params
    ax.set_xlim(-p.omega_max - 0.25, p.omega_max + 0.25)
    ax.set_ylim(-0.02, p.v_max + 0.03)
    ax.set_xlabel("omega [rad/s]")
    ax.set_ylabel("v [m/s]")
    ax.set_title(f"integrated policy pi*(u|x), M = {len(acts)}"
                 + (" (Stop bypasses it)" if pol.bypassed else ""), fontsize=10)
    ax.legend(loc="upper left", fontsize=8, framealpha=0.85)
    ax.figure.colorbar(sc, ax=ax, label="probability", shrink=0.85)


def _save(fig: Any, path: str | Path) -> Path:
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out

"""Figures: the paper's panels (Figs. 3 and 4) from a closed-loop run.

Panels, labelled as in the paper: one per descriptor coordinate (x1an, x1d, x1sim, ...), one per
derived quantity (ψan, ψd, ψsim), the errors desired − simulated, the derived errors, the
Lagrange multiplier and the input (F1an exact, F1an.ε and F1an.s of the paper's ε-method, the
commanded and the applied force). For the cart-pole these are the paper's eight panels (a)-(h).
"""

from __future__ import annotations

import os

import numpy as np

from ._io import atomic_path
from .models.base import input_labels


def plot_case(result, path: str | os.PathLike) -> None:
    """Draw the panels of one :class:`~ctc_gym.reproduce.CaseResult` into a PNG at ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cfg = result.config
    model = cfg.build_model()
    c = result.columns
    t = c["t"]
    names = model.coordinate_names
    units = model.coordinate_units
    panels = []
    for name, unit in zip(names, units):
        series = [
            (f"{name}an", f"{name}an", "k-", 2.2),
            (f"{name}d", f"{name}d", "C0--", 1.4),
            (name, f"{name}sim", "C3:", 1.6),
        ]
        if names.index(name) in model.controlled:  # q_c^an = q_c^d: draw it once
            series = series[1:]
        panels.append((f"{name} [{unit}]", series))
    for name, unit in zip(model.derived_names, model.derived_units):
        series = [
            (f"{name}an", f"{name}an", "k-", 2.2),
            (f"{name}d", f"{name}d", "C0--", 1.4),
            (name, f"{name}sim", "C3:", 1.6),
        ]
        panels.append((f"{name} [{unit}]", series))
    err = [(None, f"{n}err", f"C{i}-", 1.2, c[f"{n}d"] - c[n]) for i, n in enumerate(names)]
    panels.append((f"error desired − sim [{units[0]}]", err))
    for name, unit in zip(model.derived_names, model.derived_units):
        panels.append((f"{name} error [{unit}]", [(None, f"{name}err", "C4-", 1.2, c[f"{name}d"] - c[name])]))
    lam_keys = sorted(k[:-2] for k in c if k.startswith("lambda") and k.endswith("an"))
    panels.append(
        (
            "λ [N/m]",  # φ in m² (a squared distance) for every system of the formalism here
            [s for k in lam_keys for s in ((f"{k}an", f"{k}an", "k-", 2.2), (f"{k}d", f"{k}d", "C0--", 1.4))],
        )
    )
    ulabels = input_labels(model)
    for lab, uname, uunit in zip(ulabels, model.input_names, model.input_units):
        series = []
        if lab == "F" and "Fan_eps" in c:
            series += [
                ("Fan_eps", f"{uname}an (ε-method)", "0.7", 0.8),
                ("Fan_eps_filtered", f"{uname}an.s", "C2-", 1.4),
            ]
        series += [
            (f"{lab}an", f"{uname}an (exact)", "k-", 2.0),
            (f"{lab}_cmd", f"{uname} (controller)", "C0--", 1.4),
            (f"{lab}_applied", f"{uname} applied", "C3:", 1.6),
        ]
        panels.append((f"{uname} [{uunit}]", series))

    ncol = 2
    nrow = int(np.ceil(len(panels) / ncol))
    fig, axes = plt.subplots(nrow, ncol, figsize=(12, 2.6 * nrow), sharex=True)
    axes = np.atleast_1d(axes).ravel()
    for idx, (ax, (ylabel, series)) in enumerate(zip(axes, panels)):
        for s in series:
            if s[0] is None:
                _, label, style, lw, y = s
            else:
                key, label, style, lw = s
                if key not in c:
                    continue
                y = c[key]
            if style[0].isdigit():
                ax.plot(t, y, color=style, lw=lw, label=label)
            else:
                ax.plot(t, y, style, lw=lw, label=label)
        if any(s[0] == "Fan_eps" for s in series):
            # The ε-method ripple (±2 N) and its filter's edge transients would swamp the panel.
            ys = np.concatenate([c[s[0]] for s in series if s[0] in c and not s[0].startswith("Fan_eps")])
            lo, hi = float(np.min(ys)), float(np.max(ys))
            pad = 0.15 * (hi - lo) + 1e-9
            ax.set_ylim(lo - pad, hi + pad)
        ax.set_ylabel(ylabel)
        ax.set_title(f"({chr(ord('a') + idx)})", loc="left", fontsize=10)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="best", ncol=2)
    for ax in axes[len(panels) :]:
        ax.set_visible(False)
    for ax in axes[-ncol:]:
        ax.set_xlabel("t [s]")
    limit = cfg.plant.get("force_limit")
    mt = result.metrics
    xerr = [k for k in mt if k.startswith("max_abs_") and k.endswith("_error_m")]
    summary = ", ".join(f"{k[8:-8]} max error {mt[k] * 1e3:.2f} mm" for k in xerr)
    fig.suptitle(
        f"{cfg.name}: h = {cfg.h:g} s, force limit = {limit if limit is not None else 'none'} — {summary}",
        fontsize=11,
    )
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)

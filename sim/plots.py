"""PNG figures in the paper's layout, drawn with matplotlib's Agg canvas (never opens a window).

`plot_runs` stacks position + reference, tracking error, torque with the +-limit, and kappa (for
runs that report it); `plot_estimation` shows the three ESO estimation errors of fig. 11. Axes carry
the spec's units (m and N for a linear plant). Files are written through a temporary name.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from kappa.sim.metrics import DEFAULT_UNITS
from kappa.sim.output_files import replace_atomically
from kappa.sim.simulate import Trace

_PANEL_HEIGHT_IN = 2.1
_WIDTH_IN = 8.0


def _new_figure(rows: int) -> tuple[Figure, list]:
    fig = Figure(figsize=(_WIDTH_IN, _PANEL_HEIGHT_IN * rows + 0.6), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, 1, sharex=True, squeeze=False)[:, 0]
    for ax in axes:
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("time [s]")
    return fig, list(axes)


def _save(fig: Figure, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    return replace_atomically(path, lambda tmp: fig.savefig(tmp, dpi=120, format="png"))


def _units(units: dict[str, str] | None) -> dict[str, str]:
    return {**DEFAULT_UNITS, **(units or {})}


def plot_runs(traces: Sequence[Trace], path: str | Path, torque_limit: float, title: str = "",
              events: Sequence[tuple[float, str]] = (), units: dict[str, str] | None = None) -> Path:
    """One PNG: position and reference, error x1 - r, torque with dashed +-limit, kappa if reported;
    `events` (time [s], label), such as a fault the board raised, are dotted red lines on every panel.
    Axes are labelled in `units` (the spec's; rad and N m by default)."""
    return _save(figure_runs(traces, torque_limit, title, events, units), path)


def figure_runs(traces: Sequence[Trace], torque_limit: float, title: str = "",
                events: Sequence[tuple[float, str]] = (), units: dict[str, str] | None = None) -> Figure:
    """The Figure `plot_runs` saves."""
    units = _units(units)
    if not traces:
        raise ValueError("plot_runs needs at least one trace")
    with_kappa = [tr for tr in traces if tr.reports_kappa]
    fig, axes = _new_figure(4 if with_kappa else 3)
    angle, error, torque = axes[:3]

    same_reference = all(
        len(tr.r) == len(traces[0].r) and (tr.r == traces[0].r).all() for tr in traces[1:]
    )
    if same_reference:
        angle.plot(traces[0].t, traces[0].r, "k--", lw=1.2, label="reference")
    for tr in traces:
        line, = angle.plot(tr.t, tr.x1, lw=1.2, label=tr.label)
        if not same_reference:
            angle.plot(tr.t, tr.r, "--", color=line.get_color(), lw=0.8)
        error.plot(tr.t, tr.error, lw=1.0, color=line.get_color())
        torque.plot(tr.t, tr.u, lw=1.0, color=line.get_color())
        if tr.reports_kappa:
            axes[3].plot(tr.t, tr.kappa, lw=1.0, color=line.get_color(), label=tr.label)
    for bound in (torque_limit, -torque_limit):
        torque.axhline(bound, color="k", ls="--", lw=0.9)
    for t_event, label in events:
        for ax in axes:
            ax.axvline(t_event, color="tab:red", ls=":", lw=1.2)
        angle.annotate(label, (t_event, 1.0), xycoords=("data", "axes fraction"), xytext=(3, -12),
                       textcoords="offset points", color="tab:red", fontsize="small")
    position = "angle" if units["position"] == "rad" else "position"
    effort = "torque" if units["torque"] == "N m" else "input"
    angle.set_ylabel(f"{position} [{units['position']}]")
    error.set_ylabel(f"error x1 - r [{units['position']}]")
    torque.set_ylabel(f"{effort} [{units['torque']}]")
    angle.legend(loc="best", fontsize="small")
    if with_kappa:
        axes[3].set_ylabel("kappa [-]")
        axes[3].set_ylim(-0.05, 1.05)
    if title:
        fig.suptitle(title)
    return fig


#: The extras keys of the three ESO estimates.
_ESTIMATES = ("xh1", "xh2", "xh3")


def plot_estimation(traces: Sequence[Trace], path: str | Path, title: str = "",
                    eta_signal: str = "eta", units: dict[str, str] | None = None) -> Path:
    """One PNG of the three ESO estimation errors (see `figure_estimation`)."""
    return _save(figure_estimation(traces, title, eta_signal, units), path)


def figure_estimation(traces: Sequence[Trace], title: str = "", eta_signal: str = "eta",
                      units: dict[str, str] | None = None) -> Figure:
    """x1 - xh1, x2 - xh2 and eta - xh3 for every trace that has ESO extras.

    eta_signal "eta" compares xh3 with the true f_true + d; "eta_effective" with what a
    nominal-b ESO converges to (see Trace), which removes the input-gain bias from the picture.
    """
    if eta_signal not in ("eta", "eta_effective"):
        raise ValueError(f"eta_signal {eta_signal!r}: choose 'eta' or 'eta_effective'")
    units = _units(units)
    accel = f"{units['position']}/s^2"
    estimates = (("xh1", "x1", f"x1 - xh1 [{units['position']}]"), ("xh2", "x2", f"x2 - xh2 [{units['velocity']}]"),
                 ("xh3", eta_signal, f"{eta_signal} - xh3 [{accel}]"))
    usable = [tr for tr in traces if all(key in tr.extras for key in _ESTIMATES)]
    if not usable:
        raise ValueError("plot_estimation: no trace carries xh1, xh2, xh3 in its extras")
    fig, axes = _new_figure(len(estimates))
    for tr in usable:
        for ax, (key, true_name, _) in zip(axes, estimates):
            ax.plot(tr.t, getattr(tr, true_name) - tr.extras[key], lw=1.0, label=tr.label)
    for ax, (_, _, ylabel) in zip(axes, estimates):
        ax.set_ylabel(ylabel)
    axes[0].legend(loc="best", fontsize="small")
    if title:
        fig.suptitle(title)
    return fig

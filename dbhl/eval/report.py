"""Evaluation outputs: the JSON, a markdown table in the layout of the paper's Table I, and the
success-rate / MXD against width plots (the paper's Fig. 3)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from dbhl.files import save_figure

TERRAIN_TITLES = {"flat": "Flat (push 0.6 m/s)", "slope": "Slope (0.2)",
                  "stairs": "Stairs (0.08 m)", "realworld": "Real-world track"}


def width_key(width: float) -> str:
    return f"{width:.2f}"


def table1(results: Mapping[str, Mapping], methods: Mapping[str, Mapping] | None = None) -> str:
    """Markdown table: one row per method and metric, one column per terrain x width.

    `results` is one method's {terrain: {width: metrics}}; `methods` {name: results} for
    several (Table I compares DBHL, DBHL w/o Upper and URG). Metrics with `falls` add a row
    of falls / episodes."""
    methods = dict(methods or {"policy": results})
    first = next(iter(methods.values()))
    cols = [(t, w) for t in first for w in first[t]]
    head = "| method | metric | " + " | ".join(f"{t} {w}" for t, w in cols) + " |"
    rule = "|---|---|" + "---:|" * len(cols)
    rows = [head, rule]
    for name, res in methods.items():
        for metric, std, fmt in (("success_rate", "success_std", "{:.2f} ± {:.2f}"),
                                 ("mxd", "mxd_std", "{:.2f} ± {:.2f}")):
            cells = []
            for t, w in cols:
                m = res.get(t, {}).get(w)
                cells.append(fmt.format(m[metric], m[std]) if m else "—")
            label = "success" if metric == "success_rate" else "MXD (m)"
            rows.append(f"| {name} | {label} | " + " | ".join(cells) + " |")
        if any("falls" in m for by_width in res.values() for m in by_width.values()):
            cells = []
            for t, w in cols:
                m = res.get(t, {}).get(w)
                cells.append(f"{m['falls']}/{m['episodes']}" if m and "falls" in m else "—")
            rows.append(f"| {name} | falls | " + " | ".join(cells) + " |")
    return "\n".join(rows)


def leg_gap_table(results: Mapping[str, Mapping]) -> str:
    """The settings measured with the legs' gap (`leg_gap` in their metrics) as a markdown
    table after a blank line; "" when none was."""
    rows = [f"| {t} {w} | {g['overlap_step_share']:.2f} | {g['episodes_overlapping']} / "
            f"{m['episodes']} | {1000 * g['median_deepest_overlap_m']:.1f} / "
            f"{1000 * g['deepest_overlap_m']:.1f} |"
            for t, by_width in results.items() for w, m in by_width.items()
            if (g := m.get("leg_gap")) is not None]
    if not rows:
        return ""
    return ("\n\nThe legs' collision shapes overlapping (MuJoCo's distance sensors, upright "
            "control steps only):\n\n| setting | share of steps | episodes | deepest overlap, "
            "median / max (mm) |\n|---|---|---|---|\n" + "\n".join(rows))


def plot_against_width(results: Mapping[str, Mapping], path: str | Path,
                       methods: Mapping[str, Mapping] | None = None) -> Path:
    """Success rate and MXD against width, one column of panels per terrain."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    methods = dict(methods or {"policy": results})
    terrains = [t for t in next(iter(methods.values())) if t != "realworld"]
    if not terrains:
        terrains = list(next(iter(methods.values())))
    fig, axes = plt.subplots(2, len(terrains), figsize=(4 * len(terrains), 6), squeeze=False)
    for j, terrain in enumerate(terrains):
        for name, res in methods.items():
            widths = sorted(res.get(terrain, {}), key=float)
            xs = [float(w) for w in widths]
            for i, (key, std) in enumerate((("success_rate", "success_std"), ("mxd", "mxd_std"))):
                ys = [res[terrain][w][key] for w in widths]
                es = [res[terrain][w][std] for w in widths]
                axes[i, j].errorbar(xs, ys, yerr=es, marker="o", capsize=3, label=name)
        axes[0, j].set_title(TERRAIN_TITLES.get(terrain, terrain))
        axes[0, j].set_ylim(-0.05, 1.05)
        axes[0, j].set_ylabel("success rate")
        axes[1, j].set_ylabel("MXD (m)")
        axes[1, j].set_xlabel("path width (m)")
        for ax in axes[:, j]:
            ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    return save_figure(fig, path)



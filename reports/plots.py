"""Matplotlib figures for the assets' metadata and MLflow artifacts (headless, Agg backend)."""

from __future__ import annotations

import base64
import io

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402
from matplotlib.ticker import FixedLocator, MaxNLocator  # noqa: E402

from motion.library.generation import GENERATION_MEMBERS, members_for_generation  # noqa: E402
from motion.research.experiments import AP_AT_TRUE_K, AP_MEDIAN, AT_TRUE_K  # noqa: E402
from motion.similarity.candidate_pairs import CandidatePairs  # noqa: E402

MAX_CLUSTERS_SHOWN = 12


# a confusion heatmap writes its cells' values up to this many rows (found clusters); above,
# colour only, on thinner rows: 44 rows of written values took 0.6 s a figure on NATOPS, in every
# baseline's step, and the values are in the run's confusion.csv and the asset's metadata
CONFUSION_VALUES_UP_TO = 20


def confusion_heatmap(table: pd.DataFrame, title: str):
    """The paper's Table I as a heatmap: rows = found clusters, columns = true classes."""
    written = table.shape[0] <= CONFUSION_VALUES_UP_TO
    row_height = 0.45 if written else 0.2
    fig, ax = plt.subplots(figsize=(1.2 + 0.9 * table.shape[1], 0.9 + row_height * table.shape[0]))
    image = ax.imshow(table.to_numpy(), cmap="Blues", vmin=0, vmax=1, aspect="auto")
    ax.set_xticks(range(table.shape[1]), table.columns)
    ax.set_yticks(range(table.shape[0]), table.index, fontsize=None if written else 7)
    if written:
        for (i, j), value in np.ndenumerate(table.to_numpy()):
            ax.text(
                j,
                i,
                f"{value:.2f}",
                ha="center",
                va="center",
                color="white" if value > 0.6 else "black",
                fontsize=8,
            )
    else:
        fig.colorbar(image, ax=ax, fraction=0.05, pad=0.02)
    ax.set_xlabel("true class (column-normalised)")
    ax.set_title(title, fontsize=9)
    return fig


HEATMAP_SEGMENTS = 1000  # at most this many rows and columns in a similarity heatmap


def similarity_by_cluster(S: np.ndarray | CandidatePairs, labels: np.ndarray, title: str):
    """The similarity matrix with points ordered by cluster, cluster borders drawn (of
    candidate pairs: the shown pairs computed); above
    HEATMAP_SEGMENTS segments one in every k of that order (a figure has no more pixels, and the
    reordered copy of all n x n would cost 8 n^2 bytes)."""
    order = np.argsort(labels, kind="stable")
    if len(order) > HEATMAP_SEGMENTS:
        step = -(-len(order) // HEATMAP_SEGMENTS)
        order = order[::step]
        title = f"{title} (one segment in {step})"
    fig, ax = plt.subplots(figsize=(4.2, 3.6))
    shown = S.block(order, order) if isinstance(S, CandidatePairs) else S[np.ix_(order, order)]
    image = ax.imshow(shown, cmap="viridis")
    fig.colorbar(image, ax=ax, label="similarity")
    for edge in np.flatnonzero(np.diff(labels[order])) + 0.5:
        ax.axhline(edge, color="white", lw=0.8)
        ax.axvline(edge, color="white", lw=0.8)
    ax.set_title(title, fontsize=9)
    ax.set_xlabel("segment (ordered by cluster)")
    return fig


def sweep_curve(preferences: np.ndarray, n_clusters: np.ndarray, title: str, marks=()):
    """Number of clusters over the preference grid (log-scaled magnitude)."""
    fig, ax = plt.subplots(figsize=(5.5, 3.2))
    ax.step(-preferences, n_clusters, where="mid")
    if np.any(-np.asarray(preferences) > 0):  # identical segments: one preference, 0
        ax.set_xscale("log")
    ax.invert_xaxis()
    for label, value in marks:
        ax.axvline(-value, ls="--", lw=0.8, color="grey")
        ax.text(-value, ax.get_ylim()[1] * 0.95, label, rotation=90, fontsize=7, va="top")
    ax.set_xlabel("-preference (log scale; preference increases to the right)")
    ax.set_ylabel("clusters")
    ax.set_title(title, fontsize=9)
    return fig


PANEL_WIDTH = 0.9  # of the unit of x each cluster's panel takes; the rest is the gap


def cluster_overlays(segments, labels: np.ndarray, exemplars, channels, title: str):
    """Each cluster's segments (thin grey) overlaid with its exemplar (thick red), over
    normalised time: side by side, one panel per cluster (the MAX_CLUSTERS_SHOWN largest), one
    row per channel (at most 6), the clusters of a row on one y scale.

    One Matplotlib axes per row, the clusters placed along its x axis (cluster j's time runs
    from j to j + PANEL_WIDTH): one axes per cluster and channel, up to 72 with shared scales,
    took about 4 s per figure on NATOPS, once per clustering."""
    sizes = np.bincount(labels)
    clusters = sorted(np.argsort(-sizes, kind="stable")[:MAX_CLUSTERS_SHOWN].tolist())
    shown = list(range(min(len(channels), 6)))
    fig, axes = _panel_rows(len(shown), len(clusters))
    for row, c in enumerate(shown):
        ax = axes[row, 0]
        members, exemplar_lines = [], []
        for column, k in enumerate(clusters):
            for i in np.flatnonzero(labels == k):
                time = column + PANEL_WIDTH * np.linspace(0, 1, segments[i].n_frames)
                members.append(np.column_stack([time, segments[i].values[:, c]]))
            if exemplars is not None:
                segment = segments[int(exemplars[k])]
                time = column + PANEL_WIDTH * np.linspace(0, 1, segment.n_frames)
                exemplar_lines.append(np.column_stack([time, segment.values[:, c]]))
            if column:
                ax.axvline(column - (1 - PANEL_WIDTH) / 2, color="0.8", lw=0.8)
        ax.add_collection(LineCollection(members, colors="0.6", linewidths=0.7))
        ax.add_collection(LineCollection(exemplar_lines, colors="C3", linewidths=2))
        ax.autoscale_view()
        ax.set_ylabel(channels[c], fontsize=8)
        ax.yaxis.set_major_locator(MaxNLocator(3))
        ax.tick_params(labelsize=7)
    names = [
        f"cluster {k} {segments[int(exemplars[k])].segment_id if exemplars is not None else ''}"
        for k in clusters
    ]
    _name_panels(axes[0, 0], axes[-1, 0], names, [f"{sizes[k]} segments" for k in clusters])
    if len(clusters) < len(sizes):
        title += f" (the {len(clusters)} largest of {len(sizes)} clusters)"
    width, height = fig.get_size_inches()
    fig.suptitle(
        title + " · grey: members, red: exemplar", fontsize=9, y=1 - 0.1 / height, va="top"
    )
    return fig


def _panel_rows(n_rows: int, n_panels: int):
    """A figure of ``n_rows`` axes, one above the other, sharing x, sized for ``n_panels``
    panels side by side in each (panel j spans j .. j + PANEL_WIDTH of x): (fig, axes (n_rows,
    1))."""
    width, height = 1.9 * n_panels + 1.0, 1.4 * n_rows + 1.0  # inches
    return plt.subplots(
        n_rows,
        1,
        squeeze=False,
        sharex=True,
        figsize=(width, height),
        gridspec_kw={
            "left": 0.8 / width,
            "right": 1 - 0.1 / width,
            "bottom": 0.45 / height,
            "top": 1 - 0.6 / height,
            "hspace": 0.1,
        },
    )


def _name_panels(top, bottom, names: list[str], sizes: list[str]) -> None:
    """Panel j's name above the ``top`` axes and its size as ``bottom``'s x tick label (see
    :func:`_panel_rows`)."""
    top.set_xlim(-(1 - PANEL_WIDTH) / 2, len(names) - (1 - PANEL_WIDTH) / 2)
    for column, name in enumerate(names):
        top.text(
            column + PANEL_WIDTH / 2,
            1.03,
            name,
            fontsize=8,
            ha="center",
            transform=top.get_xaxis_transform(),
        )
    bottom.xaxis.set_major_locator(FixedLocator([j + PANEL_WIDTH / 2 for j in range(len(names))]))
    bottom.set_xticklabels(sizes)
    bottom.set_xlabel("normalised time within each cluster's panel", fontsize=8)


def png_bytes(fig, dpi: int = 90) -> bytes:
    """The figure as PNG bytes (rendered once, then used for MLflow and Dagster alike)."""
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=dpi, bbox_inches="tight")
    return buffer.getvalue()


def markdown_image(image, alt: str) -> str:
    """Markdown that shows a figure (or PNG bytes) inline as a data URI, for Dagster's metadata
    panel."""
    data = image if isinstance(image, bytes) else png_bytes(image, dpi=80)
    return f"![{alt}](data:image/png;base64,{base64.b64encode(data).decode()})"


def close(*figures) -> None:
    for fig in figures:
        plt.close(fig)


def variant_bars(rows: pd.DataFrame, title: str, algorithms=(AP_MEDIAN, AP_AT_TRUE_K)):
    """ARI of the ``algorithms`` (grouped bars) for every experiment variant ("features") of
    every model that has more than one."""
    varied = rows.groupby("model")["features"].transform("nunique") > 1
    chosen = rows[varied & rows["algorithm"].isin(algorithms)]
    table = chosen.pivot_table(index="features", columns="algorithm", values="ari", sort=False)
    fig, ax = plt.subplots(figsize=(1.6 + 0.9 * max(len(table), 1), 3.0))
    width = 0.8 / max(len(table.columns), 1)
    for number, algorithm in enumerate(table.columns):
        ax.bar(np.arange(len(table)) + number * width, table[algorithm], width, label=algorithm)
    ax.set_xticks(np.arange(len(table)) + width * (len(table.columns) - 1) / 2, table.index)
    ax.tick_params(axis="x", labelsize=7, rotation=20)
    ax.set_ylim(0, 1)
    ax.set_ylabel("ARI")
    if len(table.columns):
        ax.legend(fontsize=7)
    ax.set_title(title, fontsize=9)
    return fig


def model_bars(rows: pd.DataFrame, title: str):
    """Per motion model, on its configured similarity (each model's first "features"): ARI of
    AP at the median, AP at the true K and the best baseline at the true K."""
    first = rows.groupby("model", sort=False)["features"].transform("first")
    configured = rows[rows["features"] == first]
    models = list(configured["model"].unique())
    bars = {"AP median": [], "AP at true K": [], "best baseline at K": []}
    for model in models:
        mine = configured[configured["model"] == model].set_index("algorithm")["ari"]
        baselines = mine[mine.index.str.endswith(AT_TRUE_K) & (mine.index != AP_AT_TRUE_K)]
        bars["AP median"].append(mine.get(AP_MEDIAN, np.nan))
        bars["AP at true K"].append(mine.get(AP_AT_TRUE_K, np.nan))
        bars["best baseline at K"].append(baselines.max() if len(baselines) else np.nan)
    fig, ax = plt.subplots(figsize=(1.6 + 1.1 * len(models), 3.0))
    width = 0.8 / len(bars)
    for number, (name, values) in enumerate(bars.items()):
        ax.bar(np.arange(len(models)) + number * width, values, width, label=name)
    ax.set_xticks(np.arange(len(models)) + width, models)
    ax.set_ylim(min(0.0, float(np.nanmin(bars["AP median"] + [0.0])) - 0.05), 1.05)
    ax.set_ylabel("ARI")
    ax.legend(fontsize=7)
    ax.set_title(title, fontsize=9)
    return fig


def sweep_curves(tables: dict[str, pd.DataFrame], title: str):
    """Clusters against the preference, one panel per model (each has its own preference
    scale), from the preference sweeps' tables."""
    fig, axes = plt.subplots(1, len(tables), figsize=(2.6 * len(tables), 2.6), squeeze=False)
    for ax, (model, table) in zip(axes[0], tables.items(), strict=True):
        magnitude = -table["preference"].to_numpy()
        ax.plot(magnitude, table["n_clusters"].to_numpy(), ".-", ms=3)
        if (magnitude > 0).all():  # one point at 0 when every segment is alike
            ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("-preference", fontsize=8)
        ax.set_title(model, fontsize=9)
        ax.tick_params(labelsize=7)
    axes[0][0].set_ylabel("clusters", fontsize=8)
    fig.suptitle(title, fontsize=9, y=1.04)
    return fig


def algorithm_bars(table: pd.DataFrame, title: str):
    """Bars of ARI and NMI per algorithm (rows of an evaluation table), each labelled with its
    number of clusters; algorithms without scores (no labels) show their cluster counts."""
    shown = table.dropna(subset=["n_clusters"]) if "n_clusters" in table else table
    fig, ax = plt.subplots(figsize=(1.6 + 0.75 * len(shown), 3.2))
    x = np.arange(len(shown))
    if shown["ari"].notna().any():
        ax.bar(x - 0.2, shown["ari"], width=0.4, label="ARI")
        ax.bar(x + 0.2, shown["nmi"], width=0.4, label="NMI")
        ax.set_ylim(min(0.0, float(shown["ari"].min()) - 0.05), 1.12)
        ax.legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize=8)
        for position, k in zip(x, shown["n_clusters"], strict=True):
            ax.text(position, 1.02, f"K={int(k)}", ha="center", fontsize=7)
    else:
        ax.bar(x, shown["n_clusters"])
        ax.set_ylabel("clusters")
    ax.set_xticks(x, shown["algorithm"], rotation=45, ha="right", fontsize=8)
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    return fig


def restart_curves(restarts: pd.DataFrame, title: str):
    """Share of best-of-r trials reaching the best objective, over r, per method."""
    columns = [c for c in restarts.columns if c.startswith("hit_rate_at_")]
    r = [int(c.rsplit("_", 1)[1]) for c in columns]
    fig, ax = plt.subplots(figsize=(4.8, 3.0))
    for _, row in restarts.iterrows():
        label = f"{row['model']} {row['algorithm']} ({row['init']})"
        ax.plot(r, row[columns].to_numpy(dtype=float), marker="o", label=label)
    ax.set_xscale("log")
    ax.axhline(0.95, ls="--", lw=0.8, color="grey")
    ax.set_xlabel("restarts r")
    ax.set_ylabel("trials reaching the best")
    ax.set_ylim(0, 1.02)
    if restarts.empty:  # e.g. fewer distinct segments than K: no restart counts
        ax.text(0.5, 0.5, "no restart counts", transform=ax.transAxes, ha="center")
    else:
        ax.legend(fontsize=7)
    ax.set_title(title, fontsize=9)
    return fig


def regenerated_overlays(
    segments, labels: np.ndarray, exemplars, regenerate, channels, title: str, seed: int = 0
):
    """Each cluster's members (grey) and its exemplar regenerated towards each member's own
    start, goal and duration (dashed blue): one panel per cluster (the MAX_CLUSTERS_SHOWN
    largest; a cluster of more than GENERATION_MEMBERS: the regeneration table's sample of its
    members, by ``seed``).
    Planar data (two channels) are drawn as paths in the plane, one axes per cluster; other data
    as one row per channel (at most 3) over normalised time, the clusters side by side in one
    axes per row as in :func:`cluster_overlays`, each panel on its own scale (its range written
    in its corner): an axes per cluster and channel made this figure 2.9 s on NATOPS, most of it
    in tick layout, against 0.8 s. ``regenerate(cluster, segment)`` gives the
    regenerated positions (T, C) at the segment's frames."""
    sizes = np.bincount(labels)
    clusters = sorted(np.argsort(-sizes, kind="stable")[:MAX_CLUSTERS_SHOWN].tolist())
    planar = len(channels) == 2
    rows = 1 if planar else min(len(channels), 3)
    names = [f"cluster {k} · {segments[int(exemplars[k])].segment_id}" for k in clusters]
    # per panel (cluster) and row: the members' lines and their regenerations'
    members = [[[] for _ in range(rows)] for _ in clusters]
    regenerated = [[[] for _ in range(rows)] for _ in clusters]
    for column, k in enumerate(clusters):
        for i in members_for_generation(labels, k, GENERATION_MEMBERS, seed):
            segment = segments[int(i)]
            generated = regenerate(k, segment)
            time = column + PANEL_WIDTH * np.linspace(0, 1, segment.n_frames)
            for row in range(rows):
                if planar:
                    members[column][row].append(segment.values[:, :2])
                    regenerated[column][row].append(generated[:, :2])
                else:
                    members[column][row].append(np.column_stack([time, segment.values[:, row]]))
                    regenerated[column][row].append(np.column_stack([time, generated[:, row]]))

    def draw(ax, lines, dashed):
        ax.add_collection(LineCollection(lines, colors="0.6", linewidths=1.4))
        ax.add_collection(LineCollection(dashed, colors="C0", linewidths=0.8, linestyles="--"))
        ax.autoscale_view()
        ax.tick_params(labelsize=7)

    if planar:
        fig, axes = plt.subplots(
            1, len(clusters), squeeze=False, figsize=(2.4 * len(clusters) + 0.6, 3)
        )
        for column in range(len(clusters)):
            ax = axes[0, column]
            draw(ax, members[column][0], regenerated[column][0])
            ax.set_xlabel(channels[0], fontsize=7)
            ax.set_title(names[column], fontsize=8)
        axes[0, 0].set_ylabel(channels[1], fontsize=7)
    else:
        fig, axes = _panel_rows(rows, len(clusters))
        for row in range(rows):
            ax = axes[row, 0]
            scaled, scaled_regenerated = [], []
            for column in range(len(clusters)):
                # each panel on its own scale, as separate axes would have it: the small
                # motions of one cluster stay visible beside another's large ones
                lines, dashed = members[column][row], regenerated[column][row]
                low, high = _value_range(lines + dashed)
                scaled += [_into_band(line, low, high) for line in lines]
                scaled_regenerated += [_into_band(line, low, high) for line in dashed]
                ax.text(
                    column + 0.02,
                    0.98,
                    f"{low:.3g} .. {high:.3g}",
                    fontsize=6,
                    va="top",
                    color="0.3",
                    transform=ax.get_xaxis_transform(),
                )
                if column:
                    ax.axvline(column - (1 - PANEL_WIDTH) / 2, color="0.8", lw=0.8)
            draw(ax, scaled, scaled_regenerated)
            ax.set_ylim(-0.08, 1.2)
            ax.set_yticks([])
            ax.set_ylabel(f"{channels[row]}\n(panel's range)", fontsize=8)
        _name_panels(axes[0, 0], axes[-1, 0], names, [f"{sizes[k]} segments" for k in clusters])
    if len(clusters) < len(sizes):
        title += f" (the {len(clusters)} largest of {len(sizes)} clusters)"
    fig.suptitle(
        title + "\ngrey: members · dashed: exemplar regenerated to each member", fontsize=9
    )
    if planar:
        fig.tight_layout()
    return fig


def _value_range(lines: list[np.ndarray]) -> tuple[float, float]:
    """The lowest and highest y of ``lines`` (each (T, 2): x, y), NaNs left out (all NaN:
    NaN, which :func:`_into_band` draws at 0.5)."""
    values = np.concatenate([line[:, 1] for line in lines])
    if np.isnan(values).all():
        return float("nan"), float("nan")
    return float(np.nanmin(values)), float(np.nanmax(values))


def _into_band(line: np.ndarray, low: float, high: float) -> np.ndarray:
    """``line`` (T, 2) with its y mapped from low .. high onto 0 .. 1 (a flat range: 0.5)."""
    y = (line[:, 1] - low) / (high - low) if high > low else np.full(len(line), 0.5)
    return np.column_stack([line[:, 0], y])


MAP_MARKERS = "o^sDvP*Xh<>p"  # one shape per true class (cycling beyond 12 classes)


def segment_map_plot(
    coords: np.ndarray, clusters: np.ndarray, is_exemplar: np.ndarray, classes, title: str
):
    """The segments as points in two dimensions (motion.research.segment_map): coloured by cluster,
    exemplars as large black-edged markers, and, where the data set has labels, one marker
    shape per true class (``classes`` (m,) strings, or None)."""
    fig, ax = plt.subplots(figsize=(5.6, 4.6))
    # tab10's ten distinct hues while they suffice (tab20 pairs light and dark of one hue)
    size = 10 if len(clusters) == 0 or int(np.max(clusters)) < 10 else 20
    palette = plt.get_cmap(f"tab{size}")
    colours = [palette(int(k) % size) for k in clusters]
    shapes = (
        {name: MAP_MARKERS[k % len(MAP_MARKERS)] for k, name in enumerate(sorted(set(classes)))}
        if classes is not None
        else {}
    )
    groups = sorted(shapes) if shapes else [None]
    for name in groups:
        rows = np.ones(len(coords), bool) if name is None else np.asarray(classes) == name
        marker = shapes.get(name, "o")
        plain = rows & ~is_exemplar
        ax.scatter(
            coords[plain, 0],
            coords[plain, 1],
            s=14,
            marker=marker,
            linewidths=0,
            c=[colours[i] for i in np.flatnonzero(plain)],
            alpha=0.8,
            label=name if name is not None else None,
        )
        chosen = rows & is_exemplar
        ax.scatter(
            coords[chosen, 0],
            coords[chosen, 1],
            s=90,
            marker=marker,
            linewidths=1.2,
            edgecolors="black",
            c=[colours[i] for i in np.flatnonzero(chosen)],
            zorder=3,
        )
    if shapes:
        handles = [
            plt.Line2D([], [], ls="", marker=shapes[name], color="0.4", label=name)
            for name in groups[:MAX_CLUSTERS_SHOWN]
        ]
        ax.legend(
            handles=handles,
            title="true class",
            fontsize=7,
            title_fontsize=7,
            loc="best",
            framealpha=0.8,
        )
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_xlabel("map axis 1 (classical MDS of the similarity)", fontsize=8)
    ax.set_ylabel("map axis 2", fontsize=8)
    ax.set_title(title + " · colour: cluster, black edge: exemplar", fontsize=9)
    return fig


def exemplar_dendrogram(tree: np.ndarray, names: list[str], title: str):
    """The merging of AP's exemplars (motion.ap.target_k.merge_tree: a SciPy linkage over the
    clusters), one leaf per exemplar named ``names[k]`` (its segment id and cluster size)."""
    from scipy.cluster.hierarchy import dendrogram

    fig, ax = plt.subplots(figsize=(7.0, 0.9 + 0.22 * max(len(names), 2)))
    if len(tree):
        dendrogram(tree, labels=names, orientation="left", ax=ax, color_threshold=0)
    ax.set_xlabel("minus the merged cluster's mean similarity to its exemplar")
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    return fig

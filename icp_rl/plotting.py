"""Plots (matplotlib, the optional ``plot`` extra). Imported lazily by the result objects."""

from __future__ import annotations

from typing import Any

from .causal.plots import finish, plot_icp_result, pyplot

__all__ = ["plot_causal_graph", "plot_icp_result"]


def plot_causal_graph(graph, ax=None, path: str | None = None, title: str | None = None) -> Any:
    """Draw a causal-state graph: reward, state (selected ones highlighted), actions.

    Targets whose parents ICP could not resolve (node attribute ``unresolved``) get a
    thick red outline, and edges chosen by a fallback (edge attribute ``source`` other than
    ``"icp"``) are dashed.

    Parameters
    ----------
    graph : networkx.DiGraph
        As in
        [`icp_rl.CausalStateResult.graph`][icp_rl.CausalStateResult.graph].
    ax : matplotlib Axes, optional
    path : str, optional
        Save the figure there (PNG, PDF, ... by extension).
    title : str, optional
        Replaces the default title.
    """
    import networkx as nx

    plt = pyplot()
    if ax is None:
        fig, ax = plt.subplots(figsize=(6, 4.5))
    else:
        fig = ax.figure
    pos = nx.shell_layout(graph) if len(graph) > 2 else nx.spring_layout(graph, seed=0)
    colours = []
    for _node, attrs in graph.nodes(data=True):
        if attrs.get("kind") == "reward":
            colours.append("#f4a261")
        elif attrs.get("kind") == "action":
            colours.append("#cccccc")
        else:
            colours.append("#2a9d8f" if attrs.get("selected") else "#e9ecef")
    unresolved = [bool(a.get("unresolved")) for _n, a in graph.nodes(data=True)]
    nx.draw_networkx_nodes(graph, pos, ax=ax, node_color=colours, node_size=1400,
                           edgecolors=["#d62828" if u else "#333333" for u in unresolved],
                           linewidths=[3.0 if u else 1.0 for u in unresolved])
    nx.draw_networkx_labels(graph, pos, ax=ax, font_size=9)
    for dashed in (False, True):
        edges = [(u, v) for u, v, a in graph.edges(data=True)
                 if (a.get("source", "icp") != "icp") == dashed]
        if edges:
            nx.draw_networkx_edges(graph, pos, edgelist=edges, ax=ax, arrows=True,
                                   arrowsize=18, node_size=1400,
                                   style="dashed" if dashed else "solid",
                                   connectionstyle="arc3,rad=0.1")
    labels = {(u, v): f"p={a['pvalue']:.2g}" for u, v, a in graph.edges(data=True)
              if "pvalue" in a}
    nx.draw_networkx_edge_labels(graph, pos, edge_labels=labels, ax=ax, font_size=7)
    ax.set_title(title or "causal state: parents found by ICP (teal = selected state)",
                 fontsize=9)
    ax.set_axis_off()
    return finish(fig, ax, path)

"""The experiment's report as markdown tables (from ``report.json``): diversity of the
phase-2 data, closed-loop aggregates with intervals, paired gc/direct comparisons, missions
and the Replay/Reef agreement. Pure: a dict in, a string out."""

from __future__ import annotations

from typing import Any

__all__ = ["experiment_markdown"]

_DIV = [
    ("n_samples", "samples", "{:.0f}"),
    ("heading_spread", "heading spread 1-R", "{:.3f}"),
    ("heading_entropy_nats", "heading entropy (16 bins), nats", "{:.2f}"),
    ("goal_bearing_spread", "goal-bearing spread 1-R", "{:.4f}"),
    ("goal_bearing_std_rad", "goal-bearing std, rad", "{:.3f}"),
    ("goal_bearing_entropy_nats", "goal-bearing entropy, nats", "{:.2f}"),
    ("yaw_class_entropy_nats", "yaw-class entropy, nats", "{:.2f}"),
    ("mean_abs_turn_rate", "mean abs turn rate, rad/s", "{:.3f}"),
    ("collisions", "collisions (terrain)", "{:.0f}"),
    ("collisions_per_minute", "collisions (terrain) per minute", "{:.2f}"),
    ("edge_contacts", "contacts with the world's edge", "{:.0f}"),
    ("edge_contacts_per_minute", "edge contacts per minute", "{:.2f}"),
]


def _est(e: dict[str, Any], fmt: str = "{:.3g}") -> str:
    return f"{fmt.format(e['value'])} [{fmt.format(e['lo'])}, {fmt.format(e['hi'])}]"


def experiment_markdown(doc: dict[str, Any]) -> str:
    """Markdown tables of an experiment report (``run_experiment``'s ``report.json``)."""
    out: list[str] = []
    div = doc["diversity"]
    out += ["### Phase-2 data: exploration vs plain BC", "",
            "| measure | exploration | plain BC |", "|---|---|---|"]  # fmt: skip
    for k, name, fmt in _DIV:
        a, b = div["exploration"].get(k), div["bc_plain"].get(k)
        if a is not None and b is not None:
            out.append(f"| {name} | {fmt.format(a)} | {fmt.format(b)} |")
    rr = doc.get("collision_rate_ratio")
    if rr is not None:
        out += ["", f"Terrain collision rate, exploration / plain BC: {_est(rr)} (exact "
                f"conditional 95% interval over {rr['n']} collisions)."]  # fmt: skip
    out += ["", "### Closed loop in Reef (95% intervals: Wilson for rates, bootstrap for means)",
            "", "| run | n | reached | collisions | waypoints reached | coral visible | time s "
            "| path m | end reasons |", "|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for name, a in doc["aggregates"].items():
        ends = ", ".join(f"{k} {v}" for k, v in a["end_reasons"].items())
        out.append(
            f"| {name} | {a['n']} | {_est(a['reached'], '{:.2f}')} | "
            f"{_est(a['collisions'], '{:.2f}')} | {_est(a['waypoints_reached'])} | "
            f"{_est(a['coral_visible'])} | {_est(a['time_s'])} | {_est(a['path_m'])} | {ends} |"
        )
    out += ["", "### Paired comparisons with direct (same seeds, same start/goal pairs)", "",
            "| measure | value [95% bootstrap] |", "|---|---|"]  # fmt: skip
    for k, v in doc["comparison_gc_vs_direct"].items():
        out.append(f"| {k} | {_est(v)} |")
    ag = doc.get("agreement", [])
    if ag:
        ins = [r for r in ag if r["in_support"]]
        out += ["", "### Replay vs Reef (gc, same start and goal)", "",
                f"In support: {sum(r['agree'] for r in ins)} of {len(ins)} agree; "
                f"{len(ag) - len(ins)} of {len(ag)} left the logged support in Replay.", "",
                "| mission | Reef wp | Replay wp | Reef end | Replay end | out of support "
                "| frame offset m (mean, max) | deg (mean, max) | agree |",
                "|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
        for r in ag:
            mm, md = r.get("match_m") or [], r.get("match_deg") or []
            m_s = f"{mm[0]:.2f}, {mm[1]:.2f}" if mm else ""
            d_s = f"{md[0]:.0f}, {md[1]:.0f}" if md else ""
            out.append(
                f"| {r['mission']['name']} | {r['reef_waypoints']} | {r['replay_waypoints']} | "
                f"{r['reef_end']} | {r['replay_end']} | {r['replay_out_of_support']} | "
                f"{m_s} | {d_s} | {r['agree']} |"
            )
    out += ["", f"bc validation accuracy yaw {doc['bc_val']['yaw']:.2f}, pitch "
            f"{doc['bc_val']['pitch']:.2f}; gc yaw {doc['gc_val']['yaw']:.2f}, pitch "
            f"{doc['gc_val']['pitch']:.2f}.", "",
            "Seconds: " + ", ".join(f"{k} {v:.0f}" for k, v in doc["seconds"].items()), ""]  # fmt: skip
    return "\n".join(out)

"""The Markdown of ``sim_client paper``: the summary, one table per scenario, the cost table, the marked section."""

from __future__ import annotations

import math
import statistics
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from app.domain.params import PRESETS
from sim_client.paper.config import (
    BEGIN,
    BOUND,
    END,
    PAPER_BATTERY,
    PAPER_DELIVERY,
    PAPER_SEEN,
    PaperConfig,
    paper_figures,
)
from sim_client.paper.run import PaperResult


# ---------------------------------------------------------------------- tables
@dataclass
class Cell:
    days: int
    seen: float
    filled: float
    sd: float
    delivery: float | None
    battery: float | None


def cell(days: dict[int, dict[str, Any]], n: int) -> Cell | None:
    """Summary of the first ``n`` test days, or None unless all of them are there."""
    rows = [days[d] for d in range(n) if d in days]
    if len(rows) < n or not rows:
        return None
    filled = [float(r["filled"]) for r in rows]
    dl = [r["mean_delivery_minutes"] for r in rows if r.get("mean_delivery_minutes") is not None]
    bt = [r["mean_agv_battery"] for r in rows if r.get("mean_agv_battery") is not None]
    return Cell(
        days=len(rows),
        seen=statistics.fmean(float(r["seen"]) for r in rows),
        filled=statistics.fmean(filled),
        sd=statistics.stdev(filled) if len(filled) > 1 else 0.0,
        delivery=statistics.fmean(dl) if dl else None,
        battery=statistics.fmean(bt) if bt else None,
    )


def _f(x: float | None, fmt: str = ",.2f") -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, fmt)


def _pct(a: float, b: float, seen: float) -> str:
    return f"{100.0 * (a - b) / seen:+.2f}"


def scenario_table(res: PaperResult, s: str) -> list[str]:
    """The paper-style table of one scenario, every policy, with the published figures beside."""
    n = res.cfg.days
    paper = paper_figures(s)
    cells = {p: cell(res.days.get((s, p), {}), n) for p in res.cfg.policies}
    nb = res.cfg.n_bound
    bound = cell(res.days.get((s, BOUND), {}), nb) if res.cfg.bound else None
    ref = cells.get("myopic-ilp")
    sc = PRESETS[s]
    lines = [
        f"### {s}: {sc.description}",
        "",
        "| policy | filled (mean ± sd) | paper | % incr. vs Myopic-ILP | paper | delivery min | paper | AGV battery "
        "% | paper | gap to bound % |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for p in res.cfg.policies:
        c = cells[p]
        pf = paper.get(p)
        pm = paper.get("myopic-ilp")
        paper_inc = _pct(pf, pm, PAPER_SEEN) if pf is not None and pm is not None and p != "myopic-ilp" else "-"
        if p == "neuradp" and s in res.no_model:
            lines.append(
                f"| {p} | no model | {_f(pf)} | no model | {paper_inc} | no model | "
                f"{_f(PAPER_DELIVERY.get(p) if s == 'baseline' else None)} | no model | - | no model |"
            )
            continue
        if c is None:
            lines.append(f"| {p} | not run | {_f(pf)} | - | {paper_inc} | - | - | - | - | - |")
            continue
        inc = "-" if ref is None or p == "myopic-ilp" else _pct(c.filled, ref.filled, (c.seen + ref.seen) / 2)
        cb = cell(res.days.get((s, p), {}), nb)  # the policy on the bound's days
        gap = (
            "-"
            if bound is None or cb is None or bound.filled <= 0
            else f"{100.0 * (bound.filled - cb.filled) / bound.filled:.2f}"
        )
        lines.append(
            f"| {p} | {c.filled:,.2f} ± {c.sd:.2f} | {_f(pf)} | {inc} | {paper_inc} | {_f(c.delivery)} | "
            f"{_f(PAPER_DELIVERY.get(p) if s == 'baseline' else None)} | {_f(c.battery if sc.agvs else None)} | "
            f"{_f(PAPER_BATTERY.get(p) if s == 'baseline' else None)} | {gap} |"
        )
    seen = next((c.seen for c in [*cells.values(), bound] if c is not None), None)
    lines.append("")
    lines.append(
        f"Orders seen: {_f(seen)} a day (paper: {PAPER_SEEN:,.2f}). Upper bound: "
        + (
            f"{bound.filled:,.2f} ± {bound.sd:.2f} orders a day{bound_days_note(res.cfg)}."
            if bound
            else "not computed."
        )
    )
    return lines


def bound_days_note(cfg: PaperConfig) -> str:
    """`` on test days 0–K`` when the bound covers fewer days than the policies, else nothing."""
    return f" on test days 0–{cfg.n_bound - 1}" if cfg.n_bound < cfg.days else ""


def summary_table(res: PaperResult) -> list[str]:
    """One row per scenario: NeurADP, Myopic-ILP and HF-20 beside the paper, the bound."""
    n = res.cfg.days
    lines = [
        f"| scenario | seen | upper bound{bound_days_note(res.cfg)} | NeurADP | paper | Myopic-ILP | paper | HF-20 | "
        "paper | NeurADP − Myopic-ILP, % of seen | paper |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for s in res.cfg.scenarios:
        paper = paper_figures(s)
        c = {p: cell(res.days.get((s, p), {}), n) for p in ("neuradp", "myopic-ilp", "hf-20")}
        b = cell(res.days.get((s, BOUND), {}), res.cfg.n_bound)
        seen = next((x.seen for x in [*c.values(), b] if x is not None), None)

        def show(p: str, cells: dict[str, Cell | None] = c, scen: str = s) -> str:
            if p == "neuradp" and scen in res.no_model:
                return "no model"
            x = cells[p]
            return "-" if x is None else f"{x.filled:,.2f}"

        nm, mm = c["neuradp"], c["myopic-ilp"]
        ours = _pct(nm.filled, mm.filled, (nm.seen + mm.seen) / 2) if nm and mm and s not in res.no_model else "-"
        if s in res.no_model:
            ours = "no model"
        pn, pm = paper.get("neuradp"), paper.get("myopic-ilp")
        theirs = _pct(pn, pm, PAPER_SEEN) if pn is not None and pm is not None else "-"
        lines.append(
            f"| {s} | {_f(seen)} | {_f(b.filled if b else None)} | {show('neuradp')} | {_f(pn)} | "
            f"{show('myopic-ilp')} | {_f(pm)} | {show('hf-20')} | {_f(paper.get('hf-20'))} | {ours} | {theirs} |"
        )
    return lines


def cost_table(res: PaperResult) -> list[str]:
    """Seconds per scenario-day (the stored ``wall_s`` of each day, one process), to size a longer run."""
    n = res.cfg.days
    names = [*res.cfg.policies, *([BOUND] if res.cfg.bound else [])]
    lines = [
        "### Cost per scenario-day",
        "",
        "Wall seconds of one simulated day (or one day's bound), as each day recorded it in its own process; "
        "the sum over policies is one scenario-day of this command with `--jobs 1`.",
        "",
        "| policy | days | mean s | max s |",
        "|---|---|---|---|",
    ]
    total = 0.0
    for p in names:
        walls = [
            float(d[i]["wall_s"])
            for (s, q), d in res.days.items()
            if q == p
            for i in range(n)
            if i in d and d[i].get("wall_s") is not None
        ]
        if walls:
            total += statistics.fmean(walls)
            lines.append(f"| {p} | {len(walls)} | {statistics.fmean(walls):.2f} | {max(walls):.2f} |")
    lines += ["", f"One scenario-day, every policy above: about {total:.0f} s."]
    return lines


def render(res: PaperResult, figures: Sequence[Path], command: str, code: str | None = None) -> str:
    """The Markdown of the marked section (``code``: the code version, default: now)."""
    cfg = res.cfg
    from app.version import code_version

    code = code or code_version()

    lines = [
        BEGIN,
        "## The paper's tables (written by `sim_client paper`)",
        "",
        f"Generated by `{command}` (code {code}): test days 0–{cfg.days - 1} ({cfg.days} a scenario), "
        f"order seed {cfg.seed}, generated fleets, `{cfg.semantics}` semantics, "
        f"ILP time limit {cfg.time_limit_s:g} s, policies called in-process. "
        'Orders filled = delivered by their deadline. "% incr. vs Myopic-ILP" = '
        "(policy − Myopic-ILP) / orders seen × 100, "
        f'the paper\'s definition (its figures use its {PAPER_SEEN:,.2f} orders seen). "Gap to bound" = '
        "(upper bound − filled) / upper bound × 100, with the upper bound of `sim_client/bound.py` "
        "(an LP relaxation of each day with every arrival known, whose columns are workers' trips "
        "rounded up to whole epochs: no policy can fill more; "
        "see docs/bound.md for why it is valid and what it leaves out)"
        + (
            f"; the bound was computed on test days 0–{cfg.n_bound - 1} only (`--bound-days {cfg.n_bound}`), "
            'and every gap to it and every "upper bound" cell is over those days. '
            if cfg.bound and cfg.n_bound < cfg.days
            else ". "
        )
        + 'NeurADP runs only where `models/neuradp-<scenario>.pt` exists; elsewhere its cells say "no model". '
        "The paper publishes delivery time and AGV battery for the baseline only.",
        "",
        "### Summary: every scenario",
        "",
        *summary_table(res),
        "",
    ]
    for s in cfg.scenarios:
        lines += [*scenario_table(res, s), ""]
    lines += [*cost_table(res), ""]
    if figures:
        lines += ["### Figures", ""]
        for f in figures:
            rel = _relative(f, cfg.out.parent)
            lines.append(f"![{f.stem}]({rel})")
            lines.append("")
    lines.append(END)
    return "\n".join(lines) + "\n"


def _relative(path: Path, base: Path) -> str:
    try:
        return str(path.resolve().relative_to(base.resolve()))
    except ValueError:
        import os

        return os.path.relpath(path.resolve(), base.resolve())


def write_section(out: Path, section: str) -> None:
    """Replace the marked section of ``out`` (append it when the file has none; create the file)."""
    text = out.read_text() if out.exists() else ""
    if BEGIN in text and END in text and text.index(BEGIN) < text.index(END):
        head, rest = text.split(BEGIN, 1)
        tail = rest.split(END, 1)[1]
        text = head + section.rstrip("\n") + tail
    else:
        text = (text.rstrip("\n") + "\n\n" if text else "") + section
    out.write_text(text)

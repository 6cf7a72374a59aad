"""The PNG figures of ``sim_client paper`` (matplotlib, Agg backend): orders filled, the day's profile, training."""

from __future__ import annotations

import json
import math
import statistics
from pathlib import Path
from typing import Any

from app.domain.params import PRESETS
from sim_client.paper.config import BOUND, paper_figures
from sim_client.paper.run import PaperResult
from sim_client.paper.tables import bound_days_note, cell


# ---------------------------------------------------------------------- figures
def draw_figures(res: PaperResult, out_dir: Path) -> list[Path]:
    """Draw the PNG figures; return their paths."""
    import matplotlib

    matplotlib.use("Agg")

    out_dir.mkdir(parents=True, exist_ok=True)
    made = [orders_filled_figure(res, out_dir)]
    for draw in (day_profile_figure, training_curve_figure):
        path = draw(res, out_dir)
        if path is not None:
            made.append(path)
    return made


def orders_filled_figure(res: PaperResult, out_dir: Path) -> Path:
    """Orders filled per scenario and policy, the paper's figures as markers, the bound as a line."""
    import matplotlib.pyplot as plt

    cfg = res.cfg
    n = cfg.days
    fig, ax = plt.subplots(figsize=(15, 5.5))
    pols = list(cfg.policies)
    width = 0.8 / max(1, len(pols))
    colors = plt.get_cmap("tab10")
    for j, p in enumerate(pols):
        xs, ys, es, px, py = [], [], [], [], []
        for i, s in enumerate(cfg.scenarios):
            c = cell(res.days.get((s, p), {}), n)
            x = i - 0.4 + width * (j + 0.5)
            if c is not None and not (p == "neuradp" and s in res.no_model):
                xs.append(x)
                ys.append(c.filled)
                es.append(c.sd)
            pf = paper_figures(s).get(p)
            if pf is not None:
                px.append(x)
                py.append(pf)
        ax.bar(xs, ys, width, yerr=es, label=p, color=colors(j % 10), capsize=2)
        ax.scatter(px, py, marker="_", s=120, color="black", zorder=3, label="paper" if j == 0 else None)
    for i, s in enumerate(cfg.scenarios):
        b = cell(res.days.get((s, BOUND), {}), cfg.n_bound)
        if b is not None:
            label = "upper bound" + bound_days_note(cfg)
            ax.hlines(
                b.filled,
                i - 0.42,
                i + 0.42,
                colors="grey",
                linestyles="dashed",
                label=label if i == 0 else "_nolegend_",
            )
    ax.set_xticks(range(len(cfg.scenarios)), cfg.scenarios, rotation=25, ha="right")
    ax.set_ylabel(f"orders filled per day (mean of {n} test day(s))")
    lows = [c.filled for (s, p), d in res.days.items() if p != BOUND and (c := cell(d, n)) is not None]
    if lows:
        ax.set_ylim(min(lows) * 0.9, None)
    ax.set_title("Orders filled per scenario and policy (bars: ours ± sd; black ticks: the paper; dashed: upper bound)")
    ax.legend(fontsize=8, loc="center left", bbox_to_anchor=(1.0, 0.5))
    fig.tight_layout()
    return _save(fig, out_dir / "orders_filled.png")


def day_profile_figure(res: PaperResult, out_dir: Path) -> Path | None:
    """Orders seen and filled per hour, and the AGVs' mean battery, over the day (mean over the test days) of the
    first scenario with a series; None when no day has one."""
    import matplotlib.pyplot as plt

    cfg = res.cfg
    n = cfg.days
    pols = list(cfg.policies)
    colors = plt.get_cmap("tab10")
    s0 = next((s for s in cfg.scenarios if any(_series(res, s, p, n) for p in pols)), None)
    if s0 is None:
        return None
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(11, 7), sharex=True)
    per_hour = 60.0 / PRESETS[s0].epoch_minutes
    seen_drawn = False
    for j, p in enumerate(pols):
        ser = _series(res, s0, p, n)
        if not ser:
            continue
        seen = [statistics.fmean(x) for x in zip(*(d["seen"] for d in ser), strict=False)]
        filled = [statistics.fmean(x) for x in zip(*(d["filled"] for d in ser), strict=False)]
        hours = [(e + 0.5) / per_hour for e in range(len(seen))]
        win = max(1, round(per_hour))  # a one-hour moving sum, centred
        if not seen_drawn:
            a1.plot(hours, _hourly(seen, win), color="black", lw=1.5, label="orders seen")
            seen_drawn = True
        a1.plot(hours, _hourly(filled, win), label=p, color=colors(j % 10), lw=1.2)
        bat = [
            statistics.fmean(v for v in x if v is not None) if any(v is not None for v in x) else math.nan
            for x in zip(*(d["agv_battery"] for d in ser), strict=False)
        ]
        if any(not math.isnan(b) for b in bat):
            a2.plot(hours, bat, label=p, color=colors(j % 10), lw=1.2)
    a1.set_ylabel("orders per hour")
    a1.set_title(f"{s0}: orders seen and filled (delivered) per hour, AGV battery (mean of {n} test day(s))")
    a1.legend(ncol=5, fontsize=8)
    a2.set_ylabel("mean AGV battery (%)")
    a2.set_xlabel("hour of the day")
    a2.set_xlim(0, 24)
    fig.tight_layout()
    return _save(fig, out_dir / "day_profile.png")


def training_curve_figure(res: PaperResult, out_dir: Path) -> Path | None:
    """Each scenario model's held-out evaluations against Myopic-ILP (from the models' metadata); None without any."""
    import matplotlib.pyplot as plt

    cfg = res.cfg
    metas = []
    for s in cfg.scenarios:
        meta_path = cfg.models_dir / f"neuradp-{s}.json"
        try:
            m = json.loads(meta_path.read_text())
        except (OSError, ValueError):
            continue
        if m.get("eval_history"):
            metas.append((s, m))
    if not metas:
        return None
    fig, ax = plt.subplots(figsize=(10, 5))
    palette = plt.get_cmap("tab20")
    for j, (s, m) in enumerate(metas):
        hist = m["eval_history"]
        pts = [_points_over_myopic(h, m) for h in hist]
        xs = [h["training_day"] for h, p in zip(hist, pts, strict=True) if p is not None]
        ys = [p for p in pts if p is not None]
        if not xs:
            continue
        color = palette(j % 20)
        ax.plot(xs, ys, marker="o", ms=4, color=color, label=s)
        best = m.get("best_eval_training_day")
        if best in xs:
            ax.plot([best], [ys[xs.index(best)]], marker="o", ms=11, mfc="none", mec=color, mew=1.5)
    ax.axhline(0.0, color="black", lw=0.8)
    ax.set_xlabel("training days")
    ax.set_ylabel("points of orders seen over Myopic-ILP")
    ax.set_title(
        "NeurADP training: each model's held-out evaluations against Myopic-ILP on the same days (circled: the "
        "weights kept)"
    )
    ax.title.set_fontsize(10)
    ax.legend(fontsize=8, loc="center left", bbox_to_anchor=(1.01, 0.5))
    fig.tight_layout()
    return _save(fig, out_dir / "training_curve.png")


def _hourly(xs: list[float], win: int) -> list[float]:
    """A centred moving sum over ``win`` epochs (one hour), scaled up where the window runs off the day."""
    half = win // 2
    return [
        sum(xs[max(0, e - half) : e - half + win]) * win / len(xs[max(0, e - half) : e - half + win])
        for e in range(len(xs))
    ]


def _points_over_myopic(h: dict[str, Any], meta: dict[str, Any]) -> float | None:
    """One evaluation's points of orders seen over Myopic-ILP on the same days (as the trainer logged it, or from its
    means)."""
    if h.get("points_over_myopic") is not None:
        return float(h["points_over_myopic"])
    my, seen = h.get("myopic_mean", meta.get("myopic_eval_filled_mean")), meta.get("eval_seen")
    if isinstance(seen, list):
        seen = statistics.fmean(seen) if seen else None
    if my is None or not seen or h.get("eval_filled_mean") is None:
        return None
    return (float(h["eval_filled_mean"]) - float(my)) / float(seen) * 100.0


def _series(res: PaperResult, s: str, p: str, n: int) -> list[dict[str, list]]:
    d = res.days.get((s, p), {})
    return [d[i]["series"] for i in range(n) if i in d and isinstance(d[i].get("series"), dict)]


def _save(fig: Any, path: Path) -> Path:
    import matplotlib.pyplot as plt

    fig.savefig(path, dpi=110, metadata={"Software": None})
    plt.close(fig)
    return path

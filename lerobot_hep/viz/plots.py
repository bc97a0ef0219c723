"""Matplotlib figures for the quickstart and the benchmarks (Agg, PNG; no display, no pyplot global state).

Training curves: lerobot-train 0.6.1 with ``--wandb.enable=false`` prints "Logs will be saved locally." but writes
no metrics file: its only record is the console line it logs every ``--log_freq`` steps,

    INFO ... ot_train.py:641 step:3 smpl:6 ep:0 epch:0.07 loss:13.149 grdn:129.266 lr:4.0e-07 updt_s:6.636
    data_s:0.045 smp/s:0 loss_high:11.994 loss_low:1.155 keypose_error_m:0.090

(window averages; HEP adds ``loss_high``, ``loss_low``, ``keypose_error_m``). Keep it with
``lerobot-train ... 2>&1 | tee outputs/run.log`` (outside ``--output_dir``: lerobot-train refuses an existing one)
and pass the log, or the output dir (then ``<output_dir>.log``, ``<output_dir>/*.log`` are read), or rows.
The printed step is abbreviated above 999 (``1K``, ``2K``); :func:`parse_train_log` restores exact steps from the
log period.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable, Sequence
from pathlib import Path

_LINE = re.compile(r"\bstep:(\S+) smpl:\S+ .*")
_TOKEN = re.compile(r"(?<!\S)([A-Za-z_][\w/]*):(\S+)")
_SUFFIX = {"": 1, "K": 10**3, "M": 10**6, "B": 10**9, "T": 10**12}
# lerobot's short meter names -> readable keys (the policy's own metrics keep their names)
_RENAME = {"grdn": "grad_norm", "updt_s": "update_s", "data_s": "dataloading_s", "smp/s": "samples_per_s",
           "smpl": "samples", "ep": "episodes", "epch": "epochs"}


def _number(text: str) -> float | None:
    m = re.fullmatch(r"(-?[\d.]+(?:e[-+]?\d+)?)([KMBT]?)", text)
    if not m:
        return None
    return float(m.group(1)) * _SUFFIX[m.group(2)]


def parse_train_log(source: str | Path | Iterable[str], log_freq: int | None = None) -> list[dict]:
    """Rows ``{"step": int, "loss": float, "loss_high": ..., ...}`` from lerobot-train's console output.

    Args:
        source: a log file path, the log text, or an iterable of lines (tqdm's ``\\r`` redraws are handled).
        log_freq: lerobot-train's ``--log_freq``; inferred from the first exact steps when omitted.
    Steps printed abbreviated (``12K``) become ``previous + log_freq`` when that agrees with the abbreviation
    (to its rounding), otherwise the abbreviated value (e.g. the first line after a resume).
    """
    if isinstance(source, Path) or (isinstance(source, str) and "\n" not in source and Path(source).is_file()):
        text = Path(source).read_text(errors="replace")
    elif isinstance(source, str):
        text = source
    else:
        text = "\n".join(source)
    rows: list[dict] = []
    for line in re.split(r"[\r\n]+", text):
        m = _LINE.search(line)
        if not m:
            continue
        row: dict = {}
        for key, value in _TOKEN.findall(m.group(0)):
            number = _number(value)
            if number is not None:
                row[_RENAME.get(key, key)] = number
        raw = m.group(1)
        approx = _number(raw)
        if approx is None:
            continue
        exact = raw.isdigit()
        if not exact and rows:
            freq = log_freq or _period(rows)
            unit = _SUFFIX[raw[-1]]
            if freq and abs(rows[-1]["step"] + freq - approx) <= 0.5 * unit:
                approx = rows[-1]["step"] + freq
        row["step"] = int(round(approx))
        rows.append(row)
    return rows


def _period(rows: list[dict]) -> int | None:
    steps = [r["step"] for r in rows[-2:]]
    return steps[1] - steps[0] if len(steps) == 2 and steps[1] > steps[0] else None


def load_training_rows(source) -> list[dict]:
    """Rows from a list of dicts (returned as is), a log file, or a lerobot ``output_dir``.

    For a directory ``d``: ``d.log`` next to it, then ``d/*.log`` (sorted); the first that parses to rows wins.
    Raises ``FileNotFoundError`` naming where it looked.
    """
    if isinstance(source, (list, tuple)):
        return [dict(r) for r in source]
    path = Path(source)
    if path.is_file():
        return parse_train_log(path)
    if path.is_dir():
        candidates = [path.with_name(path.name + ".log"), *sorted(path.glob("*.log"))]
        for c in candidates:
            if c.is_file() and (rows := parse_train_log(c)):
                return rows
        raise FileNotFoundError(
            f"no lerobot-train log with metric lines in {candidates}: lerobot-train writes none itself without "
            "wandb; tee its console output (lerobot-train ... 2>&1 | tee <output_dir>.log)"
        )
    raise FileNotFoundError(f"{path} does not exist")


def _figure(nrows: int = 1, ncols: int = 1, size=(6.4, 4.0)):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(size[0] * ncols, size[1] * nrows), dpi=110, layout="constrained")
    axes = fig.subplots(nrows, ncols, squeeze=False)
    return fig, axes


def _save(fig, out_png: str | Path, title: str | None = None) -> Path:
    """Write ``fig`` (with an optional suptitle) to ``out_png``, creating its folder."""
    if title:
        fig.suptitle(title)
    out = Path(out_png)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    return out


def plot_training_curves(source, out_png: str | Path, title: str | None = None,
                         keys: Sequence[str] = ("loss", "loss_high", "loss_low")) -> Path:
    """Loss curves vs step (log y) and, when logged, the keypose error in cm on a second panel.

    Args:
        source: rows (dicts with ``step`` and the ``keys``), a lerobot-train log, or an output dir
            (:func:`load_training_rows`).
    Returns the PNG path.
    """
    rows = sorted(load_training_rows(source), key=lambda r: r["step"])
    if not rows:
        raise ValueError("no training rows to plot")
    has_error = any("keypose_error_m" in r for r in rows)
    fig, axes = _figure(1, 2 if has_error else 1)
    ax = axes[0, 0]
    styles = {"loss": dict(color="black", lw=2.0), "loss_high": dict(color="tab:orange"),
              "loss_low": dict(color="tab:blue")}
    labels = {"loss": "loss (total)", "loss_high": "loss_high (keypose CE)", "loss_low": "loss_low (diffusion)"}
    positive = True
    for key in keys:
        pts = [(r["step"], r[key]) for r in rows if key in r and math.isfinite(r[key])]
        if not pts:
            continue
        positive &= all(v > 0 for _, v in pts)
        xs, ys = zip(*pts, strict=True)
        ax.plot(xs, ys, marker="o" if len(pts) < 30 else None, ms=3, label=labels.get(key, key),
                **styles.get(key, {}))
    if positive:
        from matplotlib.ticker import FuncFormatter, NullFormatter

        ax.set_yscale("log")
        ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
        ax.yaxis.set_minor_formatter(NullFormatter())  # labelled minor ticks crowd a log axis
    ax.set_xlabel("training step")
    ax.set_ylabel("loss (window average)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    ax.set_title(title or "HEP training")
    if has_error:
        ax2 = axes[0, 1]
        pts = [(r["step"], 100 * r["keypose_error_m"]) for r in rows if "keypose_error_m" in r]
        ax2.plot(*zip(*pts, strict=True), color="tab:green", marker="o" if len(pts) < 30 else None, ms=3)
        ax2.set_xlabel("training step")
        ax2.set_ylabel("keypose error (cm)")
        ax2.set_ylim(bottom=0)
        ax2.grid(True, alpha=0.3)
        ax2.set_title("high level: argmax keypose error")
    return _save(fig, out_png)


def wilson_interval(successes: float, n: int, z: float = 1.96) -> tuple[float, float]:
    """Wilson score interval (95 % for ``z = 1.96``) of a success rate from ``successes`` out of ``n`` trials."""
    if n <= 0:
        return 0.0, 1.0
    p = successes / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)


def aggregate_success(rows: Iterable[dict]) -> dict[tuple[str, str, int], dict]:
    """Group rows by ``(task, method, demos)``: mean success over seeds and an interval.

    Interval: the row's ``ci_low``/``ci_high`` for a single row; otherwise the Wilson interval of the pooled
    episodes when every row has ``episodes``; otherwise the min..max of the seeds' success.
    """
    groups: dict[tuple[str, str, int], list[dict]] = {}
    for r in rows:
        groups.setdefault((str(r["task"]), str(r["method"]), int(r["demos"])), []).append(r)
    out = {}
    for key, rs in groups.items():
        mean = sum(float(r["success"]) for r in rs) / len(rs)
        if len(rs) == 1 and "ci_low" in rs[0] and "ci_high" in rs[0]:
            lo, hi = float(rs[0]["ci_low"]), float(rs[0]["ci_high"])
        elif all("episodes" in r for r in rs):
            n = sum(int(r["episodes"]) for r in rs)
            lo, hi = wilson_interval(sum(float(r["success"]) * int(r["episodes"]) for r in rs), n)
        else:
            lo, hi = min(float(r["success"]) for r in rs), max(float(r["success"]) for r in rs)
        out[key] = {"success": mean, "ci_low": lo, "ci_high": hi, "n_rows": len(rs)}
    return out


def plot_success_vs_demos(rows: Sequence[dict], out_png: str | Path, title: str | None = None,
                          methods: Sequence[str] | None = None) -> Path:
    """Success rate vs number of demos: one panel per task (plus the mean over tasks when there are several),
    one line per method, error bars from :func:`aggregate_success`.

    Args:
        rows: dicts with ``task``, ``method``, ``demos``, ``success`` in [0, 1]; optional ``ci_low``/``ci_high``,
            ``episodes``.
        methods: order (and subset) of the methods drawn; default: order of first appearance.
    """
    agg = aggregate_success(rows)
    if not agg:
        raise ValueError("no rows to plot")
    tasks = list(dict.fromkeys(k[0] for k in agg))
    methods = list(methods or dict.fromkeys(k[1] for k in agg))
    panels = tasks + (["mean over tasks"] if len(tasks) > 1 else [])
    ncols = min(3, len(panels))
    nrows = math.ceil(len(panels) / ncols)
    fig, axes = _figure(nrows, ncols, size=(4.6, 3.6))
    cmap = ["tab:red", "tab:blue", "tab:green", "tab:purple", "tab:orange", "tab:brown", "tab:pink", "tab:gray",
            "tab:olive", "tab:cyan"]
    colour = {m: ("black" if m == "diffusion" else cmap[i % len(cmap)]) for i, m in enumerate(methods)}
    all_demos = sorted({k[2] for k in agg})
    for p, panel in enumerate(panels):
        ax = axes[p // ncols, p % ncols]
        for m in methods:
            if panel == "mean over tasks":  # only demo counts every task has for this method
                pts = []
                for d in all_demos:
                    vals = [agg[(t, m, d)]["success"] for t in tasks if (t, m, d) in agg]
                    if len(vals) == len(tasks):
                        pts.append((d, sum(vals) / len(vals), None, None))
            else:
                pts = [(d, a["success"], a["ci_low"], a["ci_high"]) for (t, mm, d), a in sorted(agg.items())
                       if t == panel and mm == m]
            if not pts:
                continue
            # dodge methods a little along the (log) x axis so their error bars do not overlap
            dodge = 1.035 ** (methods.index(m) - (len(methods) - 1) / 2)
            xs = [q[0] * dodge for q in pts]
            ys = [q[1] for q in pts]
            err = None
            if all(q[2] is not None for q in pts):
                err = [[max(0.0, y - q[2]) for y, q in zip(ys, pts, strict=True)],
                       [max(0.0, q[3] - y) for y, q in zip(ys, pts, strict=True)]]
            ax.errorbar(xs, ys, yerr=err, marker="o", ms=4, capsize=3, lw=1.6, label=m, color=colour[m],
                        ls="--" if m == "diffusion" else "-")
        ax.set_xscale("log")
        ax.set_xlim(min(all_demos) / 1.6, max(all_demos) * 1.6)  # also when there is a single demo count
        ax.set_xticks(all_demos, [str(d) for d in all_demos])
        ax.minorticks_off()
        ax.set_ylim(-0.03, 1.03)
        ax.set_xlabel("demonstrations")
        ax.set_ylabel("success rate")
        ax.set_title(panel)
        ax.grid(True, alpha=0.3)
    legend: dict = {}
    for ax in axes.flat:
        for h, label in zip(*ax.get_legend_handles_labels(), strict=True):
            legend.setdefault(label, h)
    handles = [legend[m] for m in methods if m in legend]
    for q in range(len(panels), nrows * ncols):
        axes[q // ncols, q % ncols].set_visible(False)
    if len(panels) < nrows * ncols:  # the first empty panel holds the legend
        spare = axes[len(panels) // ncols, len(panels) % ncols]
        spare.set_visible(True)
        spare.axis("off")
        spare.legend(handles, [h.get_label() for h in handles], loc="center", title="method")
    else:
        fig.legend(handles, [h.get_label() for h in handles], loc="outside right upper", title="method")
    return _save(fig, out_png, title)


def plot_success_by_method(rows: Sequence[dict], out_png: str | Path, title: str | None = None,
                           methods: Sequence[str] | None = None) -> Path:
    """Success rate per method as horizontal bars with their intervals: one panel per (task, demos) (the ablation
    view; :func:`plot_success_vs_demos` is the demo-count view).

    Args:
        rows: as for :func:`plot_success_vs_demos`.
        methods: order (and subset) of the bars, top to bottom; default: order of first appearance.
    """
    agg = aggregate_success(rows)
    if not agg:
        raise ValueError("no rows to plot")
    tasks = list(dict.fromkeys(k[0] for k in agg))
    panels = [(t, d) for t in tasks for d in sorted({k[2] for k in agg}) if any(k[::2] == (t, d) for k in agg)]
    methods = list(methods or dict.fromkeys(k[1] for k in agg))
    ncols = min(4, len(panels))
    nrows = math.ceil(len(panels) / ncols)
    fig, axes = _figure(nrows, ncols, size=(3.6, 0.5 + 0.38 * len(methods)))
    for p, (task, demos) in enumerate(panels):
        ax = axes[p // ncols, p % ncols]
        ys = range(len(methods))
        vals = [agg.get((task, m, demos)) for m in methods]
        succ = [a["success"] if a else 0.0 for a in vals]
        err = [[max(0.0, a["success"] - a["ci_low"]) if a else 0.0 for a in vals],
               [max(0.0, a["ci_high"] - a["success"]) if a else 0.0 for a in vals]]
        colours = ["black" if m == "diffusion" else "tab:blue" if m == "hep" else "tab:gray" for m in methods]
        ax.barh(ys, succ, xerr=err, color=colours, alpha=0.85, capsize=3)
        for y, a in zip(ys, vals, strict=True):
            ax.text(0.98, y, f"{a['success']:.2f}" if a else "–", va="center", ha="right", fontsize=8)
        ax.set_yticks(list(ys), methods if p % ncols == 0 else [""] * len(methods))
        ax.invert_yaxis()
        ax.set_xlim(0, 1)
        ax.set_xlabel("success rate")
        ax.set_title(f"{task} @{demos} demos", fontsize=10)
        ax.grid(True, axis="x", alpha=0.3)
    for q in range(len(panels), nrows * ncols):
        axes[q // ncols, q % ncols].set_visible(False)
    return _save(fig, out_png, title)


def plot_learning_curves(rows: Sequence[dict], out_png: str | Path, title: str | None = None) -> Path:
    """Success (with Wilson intervals) against training steps and training time, and the training keypose error
    against steps: one row of three panels per ``(task, demos)``, its legend beside the row.

    Args:
        rows: ``benchmarks/learning_curve.py`` rows (``task``, ``method``, ``rev``, ``step``, ``train_wall_s``,
            ``success``, ``ci_low``, ``ci_high``, ``keypose_error_m``, optionally ``train_steps``); one line per
            ``(task, demos, method, seed, rev, train_steps)``.
    Returns the PNG path.
    """
    curves: dict[tuple, dict[tuple, list[dict]]] = {}
    for r in rows:
        panel = (r["task"], r["demos"])
        key = (r["method"], r["seed"], r.get("rev", ""), r.get("train_steps") or 0)
        curves.setdefault(panel, {}).setdefault(key, []).append(r)
    if not curves:
        raise ValueError("no learning-curve rows to plot")
    fig, axes = _figure(len(curves), 3, size=(5.0, 3.2))
    x_keys = (("step", 1, "training step"), ("train_wall_s", 60, "training time (min, this machine)"))
    for row, ((task, demos), panel_curves) in enumerate(sorted(curves.items())):
        for (method, seed, rev, train_steps), pts in sorted(panel_curves.items()):
            pts = sorted(pts, key=lambda r: r["step"])
            schedule = f" /{train_steps:,}" if train_steps else ""
            label = f"{method} s{seed} @{rev}{schedule}"
            for col, (x_key, scale, _) in enumerate(x_keys):
                xs = [r[x_key] / scale if r.get(x_key) is not None else float("nan") for r in pts]
                line, = axes[row, col].plot(xs, [r["success"] for r in pts], marker="o", ms=3)
                axes[row, col].fill_between(xs, [r["ci_low"] for r in pts], [r["ci_high"] for r in pts],
                                            color=line.get_color(), alpha=0.15, lw=0)
            errs = [100 * r["keypose_error_m"] if r.get("keypose_error_m") is not None else float("nan")
                    for r in pts]
            axes[row, 2].plot([r["step"] for r in pts], errs, marker="o", ms=3, color=line.get_color(), label=label)
        for col, (_, _, xlabel) in enumerate(x_keys):
            axes[row, col].set_ylim(-0.02, 1.02)
            axes[row, col].set_ylabel("success rate")
            axes[row, col].set_xlabel(xlabel)
        axes[row, 2].set_ylim(bottom=0)
        axes[row, 2].set_ylabel("training keypose error (cm)")
        axes[row, 2].set_xlabel("training step")
        axes[row, 0].set_title(f"{task} ({demos} demos)", fontsize=10, loc="left")
        for ax in axes[row]:
            ax.grid(True, alpha=0.3)
        axes[row, 2].legend(fontsize="x-small", loc="upper left", bbox_to_anchor=(1.02, 1.0))
    return _save(fig, out_png, title or "HEP learning curves")

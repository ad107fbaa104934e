"""The bench's tables and figures, made from its cells' results (nicag.cl.cell).

Each number is the mean over a (method, buffer) pair's runs (seeds x object orders) with
the half-width of the 95% confidence interval of that mean (Student's t). Written into
the bench folder:

- `table2.md` / `.csv`: mean average loss (mAL) and average forgetting (F), test sets
  without and with rotation (the paper's Table 2);
- `table3.md` / `.csv`: the final model's loss on all test and all training data, without
  and with rotation (Table 3);
- `table45.md` / `.csv`, only where cells were simulated: success rate (headline and the
  paper reading), penetration depth and volume on seen and unseen objects, and the success
  rates of the same grasps refined (Tables 4-5);
- `wall_time.csv`: mean training seconds per (method, buffer);
- `loss_matrices.json` / `.csv`: every cell's loss matrices R[i][j];
- `average_loss.png`, `average_loss_rotated.png`, `forgetting.png`,
  `forgetting_rotated.png`: the curves of the paper's Figures 4-7.

Pure numpy and matplotlib (headless); nothing here needs torch.
"""

from __future__ import annotations

import csv
import io
import json
import math
import warnings
from pathlib import Path
from typing import Callable, Iterable, Sequence

import numpy as np

from nicag.cl.simulate import PARTS as SIMULATION_PARTS
from nicag.refine import REFINE_CANDIDATES

DISPLAY_NAMES = {
    "finetune": "Fine-tune", "offline": "IID-Offline", "ewc": "EWC", "si": "SI", "er": "ER", "er-rm": "ER-RM",
    "ni-wl": "NI-WL", "ni-wl-rd": "NI-WL-RD", "ni-wl-rm": "NI-WL-RM", "ni-wl-rm-kd": "NI-WL-RM-KD",
}
BUFFERLESS = ("finetune", "offline", "ewc", "si")
BUFFERED = ("er", "er-rm", "ni-wl", "ni-wl-rd", "ni-wl-rm", "ni-wl-rm-kd")
TESTS = ("plain", "rotated")
TEST_WORDS = {"plain": "without rotation", "rotated": "with rotation"}


def display_name(method: str) -> str:
    return DISPLAY_NAMES.get(method, method)


def _order_key(method: str, buffer: int) -> tuple:
    """Table order: the buffer-free methods, then per buffer size the replay methods, then
    unknown methods alphabetically."""
    if method in BUFFERLESS:
        return (0, 0, BUFFERLESS.index(method), "", buffer)
    if method in BUFFERED:
        return (1, buffer, BUFFERED.index(method), "", 0)
    return (2, 0, 0, method, buffer)


# ---------------------------------------------------------------- statistics


def interval(values: Iterable[float]) -> tuple[float, float | None]:
    """Mean and half-width of the 95% confidence interval of the mean (Student's t,
    sample standard deviation); the half-width is None for a single value."""
    x = np.asarray(list(values), dtype=float)
    if x.size == 0:
        raise ValueError("interval of no values")
    mean = float(x.mean())
    if x.size == 1:
        return mean, None
    from scipy.stats import t

    return mean, float(t.ppf(0.975, x.size - 1) * x.std(ddof=1) / math.sqrt(x.size))


def _interval_or_none(values) -> tuple[float | None, float | None]:
    values = [v for v in values if v is not None]
    return interval(values) if values else (None, None)


def _cell(result: dict) -> tuple[str, int]:
    cell = result["cell"]
    return str(cell["method"]), int(cell.get("buffer", 0) or 0)


def group_cells(results: Iterable[dict]) -> dict[tuple[str, int], list[dict]]:
    """The results by (method, buffer), over seeds and orders, in table order."""
    groups: dict[tuple[str, int], list[dict]] = {}
    for r in results:
        groups.setdefault(_cell(r), []).append(r)
    return {k: groups[k] for k in sorted(groups, key=lambda k: _order_key(*k))}


def _buffer_share(buffer: int, runs: list[dict]) -> float | None:
    if buffer == 0:
        return 0.0
    shares = [buffer / r["train_grasps"] for r in runs if r.get("train_grasps")]
    return float(np.mean(shares)) if shares else None


def _base_row(method: str, buffer: int, runs: list[dict]) -> dict:
    return {"method": method, "name": display_name(method), "buffer": buffer,
            "buffer_share": _buffer_share(buffer, runs), "runs": len(runs)}


def _put(row: dict, prefix: str, values) -> None:
    row[f"{prefix}_mean"], row[f"{prefix}_half"] = _interval_or_none(values)


def _wall(runs: list[dict]) -> float | None:
    values = [r["wall_seconds"] for r in runs if r.get("wall_seconds") is not None]
    return float(np.mean(values)) if values else None


# ---------------------------------------------------------------- rows

TABLE2_FIELDS = [("mal", "mean_average_loss"), ("f", "average_forgetting")]
TABLE3_FIELDS = ["test_plain", "test_rotated", "train_plain", "train_rotated"]
TABLE45_FIELDS = [("success", "success_rate"), ("paper", "paper_success_rate"),
                  ("depth", "penetration_depth_cm"), ("volume", "penetration_volume_cm3")]


def table2(results: Iterable[dict]) -> list[dict]:
    """Per (method, buffer): mAL and F on the test sets without and with rotation
    (keys mal_plain_mean, mal_plain_half, f_plain_..., mal_rotated_..., f_rotated_...),
    and the mean training wall seconds."""
    rows = []
    for (method, buffer), runs in group_cells(results).items():
        row = _base_row(method, buffer, runs)
        for test in TESTS:
            for short, name in TABLE2_FIELDS:
                _put(row, f"{short}_{test}", [r["metrics"][test][name] for r in runs])
        row["wall_seconds"] = _wall(runs)
        rows.append(row)
    return rows


def table3(results: Iterable[dict]) -> list[dict]:
    """Per (method, buffer): the final model's loss (the paper's L) on all test / training
    data, without and with rotation (keys test_plain_mean, test_plain_half, ...), and
    nicag's extra wrist terms beside each (test_plain_wrist_mean, ...) where recorded."""
    rows = []
    for (method, buffer), runs in group_cells(results).items():
        row = _base_row(method, buffer, runs)
        for name in TABLE3_FIELDS:
            _put(row, name, [r["table3"][name] for r in runs])
        if all(f"{TABLE3_FIELDS[0]}_wrist" in r["table3"] for r in runs):  # cells older than the units have none
            for name in TABLE3_FIELDS:
                _put(row, f"{name}_wrist", [r["table3"][f"{name}_wrist"] for r in runs])
        rows.append(row)
    return rows


def table45(results: Iterable[dict]) -> list[dict]:
    """Per (method, buffer), over the simulated runs only: on seen and unseen objects the
    headline success rate, the paper reading's, penetration depth (cm) and volume (cm3)
    (keys seen_success_mean, seen_success_half, seen_paper_..., seen_depth_...,
    seen_volume_..., unseen_...), and the same for the refined grasps (seen_refined_...,
    unseen_refined_...; None for cells simulated before those were). [] when no cell was
    simulated."""
    rows = []
    simulated = [r for r in results if r.get("simulation")]
    for (method, buffer), runs in group_cells(simulated).items():
        row = _base_row(method, buffer, runs)
        for part in SIMULATION_PARTS:
            for short, name in TABLE45_FIELDS:
                _put(row, f"{part}_{short}", [(r["simulation"].get(part) or {}).get(name) for r in runs])
        rows.append(row)
    return rows


def _wall_time(results: Iterable[dict]) -> list[dict]:
    return [{"method": m, "buffer": b, "runs": len(runs), "wall_seconds_mean": _wall(runs)}
            for (m, b), runs in group_cells(results).items()]


# ---------------------------------------------------------------- formatting


def _finite(x) -> bool:
    return x is not None and not (isinstance(x, float) and math.isnan(x))


def _format_interval(mean, half, digits: int = 3, percent: bool = False) -> str:
    """`4.950 ± 0.120`; a percentage as `81.2 ± 3.4%`; the mean alone without a half-width."""
    if not _finite(mean):
        return "n/a"
    scale, unit = (100.0, "%") if percent else (1.0, "")
    text = f"{mean * scale:.{digits}f}"
    if _finite(half):
        text += f" ± {half * scale:.{digits}f}"
    return text + unit


def _format_buffer(buffer: int, share: float | None) -> str:
    """`48 (6.7%)`, or `—` for a method without a buffer."""
    if not buffer:
        return "—"
    return f"{buffer} ({share:.1%})" if _finite(share) else str(buffer)


def _interval_column(header: str, prefix: str, digits: int = 3, percent: bool = False) -> tuple[str, Callable]:
    return header, lambda row: _format_interval(row.get(f"{prefix}_mean"), row.get(f"{prefix}_half"), digits, percent)


METHOD_COLUMN = ("method", lambda row: row["name"])
BUFFER_COLUMN = ("buffer (share of training grasps)", lambda row: _format_buffer(row["buffer"], row["buffer_share"]))
RUNS_COLUMN = ("runs", "runs")


def markdown(rows: Sequence[dict], columns: Sequence[tuple[str, str | Callable]]) -> str:
    """A Markdown table: columns are (header, key of the row or function of the row)."""
    def cell(row, how):
        value = how(row) if callable(how) else row.get(how)
        return "" if value is None else str(value).replace("|", "\\|")

    lines = ["| " + " | ".join(h for h, _ in columns) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(cell(row, how) for _, how in columns) + " |" for row in rows]
    return "\n".join(lines) + "\n"


def _csv_text(rows: Sequence[dict], fields: Sequence[str] | None = None) -> str:
    fields = list(fields or (rows[0].keys() if rows else []))
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(fields)
    for row in rows:
        writer.writerow(["" if row.get(f) is None else row.get(f) for f in fields])
    return out.getvalue()


def _runs_line(results: Sequence[dict], rows: Sequence[dict]) -> str:
    seeds = {int(r["cell"].get("seed", 0)) for r in results}
    orders = {int(r["cell"].get("order", 0)) for r in results}
    counts = {row["runs"] for row in rows}
    grid = f"{len(seeds)} seed{'s' * (len(seeds) != 1)} × {len(orders)} order{'s' * (len(orders) != 1)}"
    if len(counts) == 1:
        n = counts.pop()
        over = f"over N = {n} run{'s' * (n != 1)} (seeds × orders: {grid})"
    else:
        over = f"over each row's runs (seeds × orders, column runs; {grid} in all)"
    note = " A single run shows its value alone." if 1 in {row["runs"] for row in rows} else ""
    return f"Mean ± half-width of the 95% confidence interval of the mean (Student's t) {over}.{note}\n"


def _table2_markdown(results, rows) -> str:
    columns = [METHOD_COLUMN, BUFFER_COLUMN, RUNS_COLUMN]
    for test in TESTS:
        word = "" if test == "plain" else " rotated"
        columns += [_interval_column(f"mAL{word}", f"mal_{test}"), _interval_column(f"F{word}", f"f_{test}")]
    columns.append(("train s", lambda row: "n/a" if not _finite(row["wall_seconds"]) else f"{row['wall_seconds']:.1f}"))
    return ("# Table 2: mean average loss (mAL) and average forgetting (F)\n\n"
            "Test sets without rotation, then with a random rotation (\"rotated\"); lower is better. "
            "train s: training wall seconds of a run, evaluation not counted.\n\n"
            + _runs_line(results, rows) + "\n" + markdown(rows, columns))


def _table3_markdown(results, rows) -> str:
    columns = [METHOD_COLUMN, BUFFER_COLUMN, RUNS_COLUMN]
    labels = {"test_plain": "test", "test_rotated": "test rotated", "train_plain": "train",
              "train_rotated": "train rotated"}
    wrist = bool(rows) and all(f"{TABLE3_FIELDS[0]}_wrist_mean" in row for row in rows)
    for name in TABLE3_FIELDS:
        columns.append(_interval_column(labels[name], name))
        if wrist:
            columns.append(_interval_column(f"{labels[name]} wrist", f"{name}_wrist"))
    note = (" L is the paper's (hand vertices, joints and KL, in its units: nicag.losses); "
            "\"wrist\" is nicag's extra wrist translation and rotation terms, trained on but not in L."
            if wrist else "")
    return ("# Table 3: the final model's loss on all test and all training data\n\n"
            f"Without and with a random rotation; lower is better.{note}\n\n"
            + _runs_line(results, rows) + "\n" + markdown(rows, columns))


def _table45_markdown(results, rows) -> str:
    columns = [METHOD_COLUMN, BUFFER_COLUMN, RUNS_COLUMN]
    for part in ("seen", "unseen"):
        columns += [_interval_column(f"{part} SR", f"{part}_success", 1, True),
                    _interval_column(f"{part} SR (paper reading)", f"{part}_paper", 1, True),
                    _interval_column(f"{part} depth (cm)", f"{part}_depth"),
                    _interval_column(f"{part} volume (cm³)", f"{part}_volume")]
    for part in ("seen", "unseen"):
        columns += [_interval_column(f"{part} refined SR", f"{part}_refined_success", 1, True),
                    _interval_column(f"{part} refined SR (paper reading)", f"{part}_refined_paper", 1, True)]
    simulated = [r for r in results if r.get("simulation")]
    return ("# Tables 4-5: grasps of the final model in simulation, seen and unseen objects\n\n"
            "SR: success rate of the headline test; SR (paper reading): the same grasps under the "
            "paper's words read literally (lenient). Penetration depth and volume: lower is better. "
            f"Refined: as many grasps, kept by their grasp energy from {REFINE_CANDIDATES} times as many generated and "
            "refined (`nicag.refine.refine_drawn`; no simulation chooses them; the model's own grasps "
            "stay the first columns).\n\n"
            + _runs_line(simulated, rows) + "\n" + markdown(rows, columns))


# ---------------------------------------------------------------- files


def write_tables(results: Sequence[dict], folder: str | Path) -> list[Path]:
    """table2.md/.csv, table3.md/.csv, table45.md/.csv (only with simulated cells) and
    wall_time.csv into `folder`; returns their paths."""
    from nicag.io import write_text_atomic

    results = list(results)
    folder = Path(folder)
    written = []

    def put(name: str, text: str):
        write_text_atomic(folder / name, text)
        written.append(folder / name)

    rows = table2(results)
    put("table2.md", _table2_markdown(results, rows))
    put("table2.csv", _csv_text(rows))
    rows = table3(results)
    put("table3.md", _table3_markdown(results, rows))
    put("table3.csv", _csv_text(rows))
    rows = table45(results)
    if rows:
        put("table45.md", _table45_markdown(results, rows))
        put("table45.csv", _csv_text(rows))
    put("wall_time.csv", _csv_text(_wall_time(results), ["method", "buffer", "runs", "wall_seconds_mean"]))
    return written


def _sorted_results(results: Iterable[dict]) -> list[dict]:
    return sorted(results, key=lambda r: (_order_key(*_cell(r)), int(r["cell"].get("seed", 0)),
                                          int(r["cell"].get("order", 0))))


def write_loss_matrices(results: Sequence[dict], folder: str | Path) -> list[Path]:
    """loss_matrices.json ({key: {cell, objects, R}}) and loss_matrices.csv (key, method,
    buffer, seed, order, test, i, j, loss; the lower triangle j <= i only, an empty loss
    where none was measured)."""
    from nicag.io import write_text_atomic

    folder = Path(folder)
    results = _sorted_results(results)
    matrices = {r["key"]: {"cell": r["cell"], "objects": r.get("objects"), "R": r["R"]} for r in results}
    rows = []
    for r in results:
        method, buffer = _cell(r)
        for test in r["R"]:
            for i, line in enumerate(r["R"][test]):
                for j in range(i + 1):
                    value = line[j] if j < len(line) else None
                    rows.append({"key": r["key"], "method": method, "buffer": buffer,
                                 "seed": r["cell"].get("seed", 0), "order": r["cell"].get("order", 0),
                                 "test": test, "i": i, "j": j, "loss": None if not _finite(value) else value})
    paths = [folder / "loss_matrices.json", folder / "loss_matrices.csv"]
    write_text_atomic(paths[0], json.dumps(matrices, indent=1))
    write_text_atomic(paths[1], _csv_text(rows, ["key", "method", "buffer", "seed", "order", "test", "i", "j", "loss"]))
    return paths


FIGURES = {  # file stem: (metrics key, test, y label, title)
    "average_loss": ("average_losses", "plain", "average test loss", "Average test loss $L_i$, test without rotation"),
    "average_loss_rotated": ("average_losses", "rotated", "average test loss",
                             "Average test loss $L_i$, test with rotation"),
    "forgetting": ("forgetting_curve", "plain", "forgetting",
                   "Forgetting $\\max(L_i - L_{i-1}, 0)$, test without rotation"),
    "forgetting_rotated": ("forgetting_curve", "rotated", "forgetting",
                           "Forgetting $\\max(L_i - L_{i-1}, 0)$, test with rotation"),
}


def _curves(runs: list[dict], key: str, test: str) -> np.ndarray:
    """The runs' curves as rows of one array, NaN-padded to the longest."""
    curves = [[np.nan if v is None else float(v) for v in r["metrics"][test][key]] for r in runs]
    width = max((len(c) for c in curves), default=0)
    return np.array([c + [np.nan] * (width - len(c)) for c in curves], dtype=float).reshape(len(curves), width)


def plot_curves(results: Sequence[dict], folder: str | Path) -> list[Path]:
    """The four figures: one panel per buffer size, one curve per method (the mean over
    runs, a band from the lowest to the highest run where there are several); the methods
    without a buffer are drawn in every panel. [] for no results."""
    results = list(results)
    if not results:
        return []
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from nicag.io import atomic_path

    groups = group_cells(results)
    methods = list(dict.fromkeys(m for m, _ in groups))
    palette = matplotlib.colormaps["tab10" if len(methods) <= 10 else "tab20"]
    colours = {m: palette(k % palette.N) for k, m in enumerate(methods)}
    buffers = sorted({b for _, b in groups if b > 0}) or [0]
    shares = {b: _buffer_share(b, [r for (_, bb), runs in groups.items() if bb == b for r in runs]) for b in buffers}
    folder = Path(folder)
    written = []
    for stem, (key, test, ylabel, title) in FIGURES.items():
        fig, axes = plt.subplots(1, len(buffers), figsize=(4.8 * len(buffers) + 2.2, 4.2), sharey=True,
                                 squeeze=False, layout="constrained")
        handles = {}
        for ax, b in zip(axes[0], buffers):
            for (method, buffer), runs in groups.items():
                if buffer not in (0, b):
                    continue
                curves = _curves(runs, key, test)
                if curves.shape[1] == 0 or np.isnan(curves).all():  # e.g. the forgetting of a joint model
                    continue
                x = np.arange(1, curves.shape[1] + 1)
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", RuntimeWarning)  # a column no run reached
                    mean, low, high = np.nanmean(curves, 0), np.nanmin(curves, 0), np.nanmax(curves, 0)
                style = "--" if buffer == 0 else "-"
                (line,) = ax.plot(x, mean, style, color=colours[method], marker="o", markersize=3,
                                  label=display_name(method))
                if len(runs) > 1:
                    ax.fill_between(x, low, high, color=colours[method], alpha=0.15, linewidth=0)
                handles.setdefault(display_name(method), line)
            ax.set_xlabel("experiences seen")
            ax.xaxis.get_major_locator().set_params(integer=True)
            ax.grid(alpha=0.3)
            if b:
                share = f" ({shares[b]:.1%} of the training grasps)" if _finite(shares[b]) else ""
                ax.set_title(f"buffer {b}{share}", fontsize=10)
            else:
                ax.set_title("no buffer", fontsize=10)
        axes[0][0].set_ylabel(ylabel)
        runs_text = "mean over runs, band: min..max" if any(len(r) > 1 for r in groups.values()) else "one run each"
        fig.suptitle(f"{title} ({runs_text})", fontsize=11)
        fig.legend(list(handles.values()), list(handles), loc="outside right upper", fontsize=9)
        path = folder / f"{stem}.png"
        folder.mkdir(parents=True, exist_ok=True)
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=120, format="png")
        plt.close(fig)
        written.append(path)
    return written


def write_report(results: Sequence[dict], folder: str | Path) -> list[Path]:
    """Every table, the loss matrices and the figures into `folder`; returns the paths."""
    from nicag.errors import InputError

    results = list(results)
    if not results:
        raise InputError("no cell results to report")
    return write_tables(results, folder) + write_loss_matrices(results, folder) + plot_curves(results, folder)


def load_results(folder: str | Path) -> list[dict]:
    """Every `result.json` under `folder` (a bench folder's `cells/*/`), in table order."""
    return _sorted_results(json.loads(p.read_text()) for p in sorted(Path(folder).rglob("result.json")))

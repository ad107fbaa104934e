"""The report of a `nicag run`: summary.json, report.md, a self-contained report.html
(pictures inlined) and the pictures themselves under pictures/.

It shows the loss matrix and the average-loss and forgetting curves; each object's
success rate and penetration after every experience, re-queue events marked; tables
shaped like the paper's Tables 4 and 5 for seen and unseen objects (the headline test,
the paper's lenient reading beside it, random wrists as the floor); and pictures of
generated grasps in simulation, captioned with their verdicts.
"""

from __future__ import annotations

import base64
import html
import json
from pathlib import Path
from typing import Callable

import numpy as np

from nicag.run.budget import budget_rates, refined_at

PICTURES = "pictures"
FIGURE_FILES = ("loss_matrix.png", "average_loss.png", "forgetting.png", "success_rate.png", "penetration.png")


def loss_matrix(state: dict) -> list[list[float | None]]:
    """R[i][j]: the test loss of experience j after training through experience i."""
    n = len(state["records"])
    return [[r["test_losses"][j] if j < len(r["test_losses"]) else None for j in range(n)] for r in state["records"]]


def _mean(values) -> float | None:
    values = [v for v in values if v is not None]
    return float(np.mean(values)) if values else None


def _refined(quality: dict | None) -> dict:
    return (quality or {}).get("refined") or {}


def _table_row(split: str, judged: dict, baseline: dict) -> dict:
    """Means over the objects of one split: the model's grasps, the same refined, random wrists and the same refined."""
    names = list(judged)
    row = {"objects": split, "count": len(names)}
    for prefix, pick in (("", lambda q: q), ("refined_", _refined)):
        for key in ("success_rate", "paper_success_rate", "penetration_depth_cm", "penetration_volume_cm3"):
            row[prefix + key] = _mean(pick(judged[n]).get(key) for n in names)
        row[prefix + "random_success_rate"] = _mean(pick(baseline.get(n)).get("success_rate") for n in names)
    return row


def summary(state: dict, setup) -> dict:
    """The run's numbers (what summary.json holds and the report shows)."""
    from nicag.metrics import summarize

    records = state["records"]
    R = loss_matrix(state)
    metrics = summarize(np.array([[np.nan if x is None else x for x in row] for row in R])) if R else {}
    last = records[-1] if records else {"seen": {}, "unseen": {}}
    steps = last.get("refine_steps")
    baseline = refined_at(state["baseline"] or {}, steps)  # random wrists refined as the model's grasps were
    budgets = {}
    for split in ("seen", "unseen"):
        for who, judged in (("model", last[split]), ("random", {n: baseline[n] for n in last[split] if n in baseline})):
            for budget, rate in budget_rates(judged, list(judged)).items():
                budgets.setdefault(budget, {})[f"{who}_{split}"] = rate
    return {
        "hand": setup.hand.spec.name, "strategy": setup.strategy, "preset": setup.preset.name, "seed": setup.seed,
        "threshold": setup.threshold, "max_requeues": setup.max_requeues,
        "experiences": [e["key"] for e in state["experiences"]],
        "R": R, "metrics": metrics,
        "tables45": [_table_row("seen", last["seen"], baseline), _table_row("unseen", last["unseen"], baseline)],
        "final": {"seen": last["seen"], "unseen": last["unseen"]},
        "random_wrists": baseline,
        "requeues": state["events"], "skipped": state["skipped"],
        "train_seconds": float(sum(r["train_seconds"] for r in records)),
        "success_test": next(iter(last["seen"].values()), {}).get("success_test"),
        "refine_steps": steps,
        "refine_budgets": budgets if len(budgets) > 1 else {},
    }


# ---- pictures -------------------------------------------------------------------------------------
def _figure():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> Path:
    from nicag.io import atomic_path

    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=100, format="png")
    _figure().close(fig)
    return path


def _short(name: str) -> str:
    return name.split("/", 1)[-1]


def plot_loss_matrix(result: dict, path: Path) -> Path:
    plt = _figure()
    R = np.array([[np.nan if x is None else x for x in row] for row in result["R"]], dtype=float)
    labels = [_short(k) for k in result["experiences"]]
    size = 2.5 + 0.45 * len(labels)
    fig, ax = plt.subplots(figsize=(size + 1.2, size))
    image = ax.imshow(np.ma.masked_invalid(R), cmap="viridis")
    fig.colorbar(image, ax=ax, label="test loss")
    ax.set_xticks(range(len(labels)), labels, rotation=60, ha="right", fontsize=8)
    ax.set_yticks(range(len(labels)), labels, fontsize=8)
    ax.set_xlabel("test set of experience j")
    ax.set_ylabel("after training through experience i")
    ax.set_title("loss matrix R[i][j]")
    fig.tight_layout()
    return _save(fig, path)


def plot_curve(values, ylabel: str, title: str, path: Path, events=()) -> Path:
    plt = _figure()
    fig, ax = plt.subplots(figsize=(6.4, 3.8))
    x = np.arange(1, len(values) + 1)
    ax.plot(x, values, marker="o")
    for event in events:
        ax.axvline(event["after_experience"] + 1, color="tab:red", alpha=0.3, linestyle="--")
    ax.xaxis.get_major_locator().set_params(integer=True)
    ax.set_xlabel("experiences learned")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return _save(fig, path)


def _value(quality: dict, key: str) -> float:
    """What the loop judges by: the refined grasps' figure when there are refined grasps."""
    return _refined(quality).get(key, quality[key])


def plot_per_object(state: dict, key: str, ylabel: str, title: str, path: Path, percent: bool = False) -> Path:
    """One line per object (seen solid from when it is first learned, unseen dashed), the
    re-queue events marked where they were decided."""
    plt = _figure()
    fig, ax = plt.subplots(figsize=(7.6, 4.2))
    records = state["records"]
    names = list(dict.fromkeys(n for r in records for n in r["seen"]))
    unseen = list(records[-1]["unseen"]) if records else []
    scale = 100.0 if percent else 1.0
    for name in names + unseen:
        split = "unseen" if name in unseen else "seen"
        xs = [r["experience"] + 1 for r in records if name in r[split]]
        ys = [_value(r[split][name], key) * scale for r in records if name in r[split]]
        ax.plot(xs, ys, marker="o", linestyle="--" if split == "unseen" else "-",
                label=_short(name) + (" (unseen)" if split == "unseen" else ""))
    if percent:
        ax.set_ylim(-3, 103)
    for event in state["events"]:
        x = event["after_experience"] + 1
        ax.axvline(x, color="tab:red", alpha=0.3, linestyle=":")
        ax.annotate(f"re-queue {_short(event['object'])}", (x, ax.get_ylim()[1]), rotation=90, va="top",
                    ha="right", fontsize=7, color="tab:red")
    ax.xaxis.get_major_locator().set_params(integer=True)
    ax.set_xlabel("experiences learned")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.0, 0.5))
    fig.tight_layout()
    return _save(fig, path)


def _grasp_pictures(out: Path, state: dict, setup, say) -> list[tuple[str, Path]]:
    """The final model's judged grasps on the best and worst seen object and one unseen one,
    simulated under the headline test and captioned with each verdict."""
    from nicag.errors import NicagError
    from nicag.model import load_checkpoint
    from nicag.model.generate import generate_grasps

    records = state["records"]
    if not records:
        return []
    final = records[-1]
    seen = sorted(final["seen"], key=lambda n: -_value(final["seen"][n], "success_rate"))
    chosen = list(dict.fromkeys(seen[:1] + seen[-1:] + list(final["unseen"])[:1]))
    objects = {o.name: o for o in setup.objects + setup.unseen}
    model = load_checkpoint(out / "model.pt", hand=setup.hand)
    pictures = []
    try:
        from nicag.sim.render import render_grasps

        for name in chosen:
            def draw(m, obj=objects[name]):
                return generate_grasps(model, obj, n=m, seed=setup.seed)

            if setup.preset.refine_steps:
                from nicag.refine import refine_drawn

                grasps = refine_drawn(setup.hand, objects[name], draw, setup.preset.judge_grasps,
                                      candidates=setup.preset.refine_candidates,
                                      steps=final.get("refine_steps") or setup.preset.refine_steps, seed=setup.seed)
            else:
                grasps = draw(setup.preset.judge_grasps)
            split = "unseen" if name in final["unseen"] else "seen"
            file = out / PICTURES / f"grasps_{_short(name).replace('/', '_')}.png"
            render_grasps(setup.hand, objects[name], grasps[:min(8, len(grasps))], file, cols=4, simulate=True)
            rate = _value(final[split][name], "success_rate")
            what = "refined grasps" if setup.preset.refine_steps else "grasps"
            pictures.append((f"{name} ({split}): the first 8 of {setup.preset.judge_grasps} {what}, success rate "
                             f"{rate:.0%}, each after the headline test", file))
    except (NicagError, ImportError, RuntimeError) as exc:
        say(f"report: no grasp pictures ({exc})")
    return pictures


# ---- the report -------------------------------------------------------------------------------------
def _fmt(value, digits: int = 3, percent: bool = False) -> str:
    if value is None or (isinstance(value, float) and not np.isfinite(value)):
        return "-"
    return f"{value * 100:.1f}%" if percent else f"{value:.{digits}g}"


def _tables(result: dict, state: dict) -> dict[str, tuple[list[str], list[list[str]]]]:
    """Every table of the report as (header, rows) of text."""
    tables = {}
    header = ["objects", "grasps", "count", "success rate (headline)", "success rate (paper reading)", "depth (cm)",
              "volume (cm^3)", "random wrists (headline)"]
    rows = []
    for r in result["tables45"]:
        for label, prefix in (("model", ""), ("model + refinement", "refined_")):
            if r.get(prefix + "success_rate") is None:
                continue
            rows.append([r["objects"], label, str(r["count"]), _fmt(r[prefix + "success_rate"], percent=True),
                         _fmt(r[prefix + "paper_success_rate"], percent=True), _fmt(r[prefix + "penetration_depth_cm"]),
                         _fmt(r[prefix + "penetration_volume_cm3"]), _fmt(r[prefix + "random_success_rate"], percent=True)])
    tables["tables45"] = (header, rows)
    rows = []
    for split in ("seen", "unseen"):
        for name, q in result["final"][split].items():
            top = sorted(q["reasons"].items(), key=lambda kv: -kv[1])[:2]
            base = result["random_wrists"].get(name, {})
            refined = _refined(q)
            rows.append([name, split, _fmt(q["success_rate"], percent=True), _fmt(q["paper_success_rate"], percent=True),
                         _fmt(q["penetration_depth_cm"]), _fmt(refined.get("success_rate"), percent=True),
                         _fmt(refined.get("penetration_depth_cm")), _fmt(base.get("success_rate"), percent=True),
                         _fmt(_refined(base).get("success_rate"), percent=True),
                         ", ".join(f"{k} {v}" for k, v in top) or "-"])
    tables["objects"] = (["object", "split", "success rate", "paper reading", "depth (cm)", "refined: success rate",
                          "refined: depth (cm)", "random wrists", "random wrists refined", "main failures (model)"], rows)
    tables["experiences"] = (
        ["#", "experience", "why", "epochs", "train (s)", "re-queued after it"],
        [[str(e["index"] + 1), e["key"], e["reason"], str(r["epochs"]), f"{r['train_seconds']:.1f}",
          ", ".join(r["requeued"]) or "-"] for e, r in zip(state["experiences"], state["records"])])
    budgets = result.get("refine_budgets") or {}
    tables["budgets"] = (
        ["refinement steps", "seen: model refined", "seen: random wrists refined", "unseen: model refined",
         "unseen: random wrists refined", "kept"],
        [[steps, _fmt(b.get("model_seen"), percent=True), _fmt(b.get("random_seen"), percent=True),
          _fmt(b.get("model_unseen"), percent=True), _fmt(b.get("random_unseen"), percent=True),
          "yes" if str(result.get("refine_steps")) == steps else "-"]
         for steps, b in sorted(budgets.items(), key=lambda kv: int(kv[0]))])
    n = len(result["R"])
    tables["R"] = (["after \\ on"] + [str(j + 1) for j in range(n)],
                   [[str(i + 1)] + [_fmt(x) for x in row] for i, row in enumerate(result["R"])])
    return tables


def _markdown_table(header, rows) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(c.replace("|", "\\|") for c in row) + " |" for row in rows]
    return "\n".join(lines)


def _html_table(header, rows) -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in row) + "</tr>" for row in rows)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def _sections(result: dict, state: dict, figures: dict, grasps: list, candidates: int = 1) -> list[tuple[str, list]]:
    """The report's sections: (title, [("text", str) | ("table", key) | ("picture", caption, path)])."""
    m = result["metrics"]
    headline = ("The headline success test: the grasp is closed on the object and must hold it against gravity "
                "in six directions after a shake, touching it with at least two fingers, with the initial overlap "
                "bounded. The paper's lenient reading (gravity along -z only, any contact) is given beside it, "
                "and random wrist poses facing the object are the floor. 'model' rows are the model's own grasps, "
                "as the paper judges them; 'model + refinement' rows are the model's grasps after a short annealing "
                "of the grasp energy (nicag.refine, DVGG's refinement step), as many kept by their energy from "
                f"{candidates} times as many drawn, compared with random wrists refined and kept "
                "the same way; the re-queue threshold applies to the refined grasps when there are any.")
    budget_parts = []
    if result.get("refine_budgets"):
        budget_parts = [("text", f"Refinement budget: {result['refine_steps']} steps. Every judging refined the "
                                 "grasps with each number of steps below; the run keeps the one at which its refined "
                                 "grasps held most often above random wrists refined the same way, on its seen objects "
                                 "(the unseen objects have no say), and the "
                                 "refined figures above are at it. The others are shown for comparison."),
                        ("table", "budgets")]
    events = result["requeues"]
    short = {(s["object"], s["round"]) for s in result["skipped"]}
    requeue_text = ("; ".join(f"{e['object']} after experience {e['after_experience'] + 1}: {e['reason']}"
                              + (" (too few fresh grasps: skipped)" if (e["object"], e["round"]) in short else "")
                              for e in events)
                    or "no object was re-queued")
    return [
        ("Run", [("text", f"Hand {result['hand']}, strategy {result['strategy']}, preset {result['preset']}, "
                          f"seed {result['seed']}; {len(result['experiences'])} experiences; objects whose success "
                          f"rate is below {result['threshold']:.0%} go back for fresh data at most "
                          f"{result['max_requeues']} time(s). Training took {result['train_seconds']:.0f} s."),
                 ("text", f"Re-queued: {requeue_text}."),
                 *[("text", f"Warning after experience {r['experience'] + 1}: {r['collapse']}")
                   for r in state["records"] if r.get("collapse")],
                 ("table", "experiences")]),
        ("Grasps judged in simulation (shaped like the paper's Tables 4 and 5)",
         [("text", headline), ("table", "tables45"), ("table", "objects"), *budget_parts]),
        ("Success rate and penetration over time",
         [("picture", "Success rate of each object after every experience (dashed: unseen; red: re-queues)",
           figures["success_rate.png"]),
          ("picture", "Penetration depth of each object's generated grasps", figures["penetration.png"])]),
        ("Learning without forgetting",
         [("text", f"Mean average loss (Eq. 8) {_fmt(m.get('mean_average_loss'))}, average forgetting (Eq. 9) "
                   f"{_fmt(m.get('average_forgetting'))}. The loss is the paper's L in its units (hand "
                   f"vertices, joints and KL; nicag.losses), without nicag's extra wrist terms."),
          ("table", "R"),
          ("picture", "Loss matrix", figures["loss_matrix.png"]),
          ("picture", "Average loss L_i over the experiences seen", figures["average_loss.png"]),
          ("picture", "Forgetting after each experience", figures["forgetting.png"])]),
        ("Generated grasps", [("picture", caption, path) for caption, path in grasps]
         or [("text", "No pictures (no OpenGL backend for offscreen rendering).")]),
    ]


_STYLE = """body{font-family:sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;color:#222}
table{border-collapse:collapse;margin:1em 0;font-size:90%}td,th{border:1px solid #bbb;padding:3px 8px;text-align:left}
th{background:#eee}img{max-width:100%;border:1px solid #ddd}figure{margin:1.5em 0}figcaption{font-size:90%;color:#555}"""

# tells a reader (and the test that opens the page in a browser) how many pictures loaded
_SCRIPT = """window.addEventListener('load',function(){var i=document.images,n=0;for(var k=0;k<i.length;k++)
{if(i[k].complete&&i[k].naturalWidth>0)n++;}document.body.setAttribute('data-images-loaded',n+' of '+i.length);});"""


def write_report(out: Path, state: dict, result: dict, setup, say: Callable[[str], None] | None = None) -> list[Path]:
    """Write the pictures, report.md and report.html into `out`; returns the files."""
    from nicag.io import write_text_atomic

    say = say or (lambda message: None)
    out = Path(out)
    folder = out / PICTURES
    folder.mkdir(parents=True, exist_ok=True)
    m = result["metrics"]
    refined = ", grasps refined" if setup.preset.refine_steps else ""
    figures = {
        "loss_matrix.png": plot_loss_matrix(result, folder / "loss_matrix.png"),
        "average_loss.png": plot_curve(m.get("average_losses", []), "average test loss L_i", "average loss",
                                       folder / "average_loss.png", result["requeues"]),
        "forgetting.png": plot_curve(m.get("forgetting_curve", []), "forgetting", "forgetting",
                                     folder / "forgetting.png", result["requeues"]),
        "success_rate.png": plot_per_object(state, "success_rate", "success rate (%)",
                                            f"success rate (headline test{refined})", folder / "success_rate.png",
                                            percent=True),
        "penetration.png": plot_per_object(state, "penetration_depth_cm", "depth (cm)",
                                           f"penetration depth{refined}", folder / "penetration.png"),
    }
    grasps = _grasp_pictures(out, state, setup, say)
    tables = _tables(result, state)
    sections = _sections(result, state, figures, grasps, setup.preset.refine_candidates)
    title = f"nicag run: {result['hand']}, {result['strategy']}"
    md, body = [f"# {title}", ""], [f"<h1>{html.escape(title)}</h1>"]
    for heading, parts in sections:
        md += [f"## {heading}", ""]
        body.append(f"<h2>{html.escape(heading)}</h2>")
        for part in parts:
            if part[0] == "text":
                md += [part[1], ""]
                body.append(f"<p>{html.escape(part[1])}</p>")
            elif part[0] == "table":
                md += [_markdown_table(*tables[part[1]]), ""]
                body.append(_html_table(*tables[part[1]]))
            else:
                caption, path = part[1], Path(part[2])
                md += [f"![{caption}]({path.relative_to(out).as_posix()})", "", f"*{caption}*", ""]
                data = base64.b64encode(path.read_bytes()).decode()
                body.append(f'<figure><img alt="{html.escape(caption)}" src="data:image/png;base64,{data}">'
                            f"<figcaption>{html.escape(caption)}</figcaption></figure>")
    write_text_atomic(out / "report.md", "\n".join(md))
    page = (f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
            f"<style>{_STYLE}</style><script>{_SCRIPT}</script></head><body>{''.join(body)}</body></html>")
    write_text_atomic(out / "report.html", page)
    return [out / "report.md", out / "report.html", *figures.values(), *(p for _, p in grasps)]


def read_summary(out: str | Path) -> dict:
    return json.loads((Path(out) / "summary.json").read_text())

"""nicag.cl.report: the bench's tables, loss matrices and figures from hand-made cell results."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

from nicag.cl import report
from nicag.errors import InputError
from nicag.metrics import summarize

N = 3  # experiences per stream
OBJECTS = ["household/mug_00", "household/bowl_01", "tools/drill_02"]


def loss_matrix(base: float, seed: int) -> list[list[float | None]]:
    """A lower-triangular R: the loss on experience j rises the longer ago it was learned."""
    return [[round(base + 0.1 * (i - j) + 0.05 * j + 0.01 * seed, 6) if j <= i else None for j in range(N)]
            for i in range(N)]


def make_result(method: str, buffer: int, seed: int, order: int = 0, base: float = 1.0, simulation=None) -> dict:
    R = {"plain": loss_matrix(base, seed), "rotated": loss_matrix(base + 0.5, seed)}
    metrics = {k: summarize(np.array([[np.nan if x is None else x for x in row] for row in m])) for k, m in R.items()}
    result = {
        "cell": {"method": method, "buffer": buffer, "seed": seed, "order": order},
        "key": f"{method}_m{buffer}_s{seed}_o{order}",
        "objects": OBJECTS,
        "R": R,
        "metrics": metrics,
        "table3": {"test_plain": base + 0.2 + 0.01 * seed, "test_rotated": base + 0.7 + 0.01 * seed,
                   "train_plain": base + 0.1 + 0.02 * seed, "train_rotated": base + 0.6 + 0.02 * seed},
        "train_grasps": 720,
        "wall_seconds": 90.0 + 10 * seed + base,
        "experience_seconds": [30.0] * N,
        "epochs": [5] * N,
    }
    if simulation is not None:
        result["simulation"] = simulation
    return json.loads(json.dumps(result))  # as a bench reads it back


def simulation(rate: float) -> dict:
    part = {"success_rate": rate, "paper_success_rate": min(1.0, rate + 0.2), "penetration_depth_cm": 0.4,
            "penetration_volume_cm3": 1.5, "objects": 2, "grasps": 40}
    return {"seen": part, "unseen": {**part, "success_rate": rate / 2}}


@pytest.fixture
def results():
    # deliberately out of table order; two runs for finetune and er m48, one for the rest
    return [
        make_result("custom", 48, 0, base=1.3),
        make_result("er", 192, 0, base=0.8),
        make_result("er", 48, 0, base=0.9),
        make_result("finetune", 0, 0, base=1.2),
        make_result("ni-wl", 48, 0, base=0.85),
        make_result("er", 48, 1, base=0.9),
        make_result("offline", 0, 0, base=0.7),
        make_result("finetune", 0, 1, base=1.2),
    ]


ORDER = [("finetune", 0), ("offline", 0), ("er", 48), ("ni-wl", 48), ("er", 192), ("custom", 48)]


def t_half(values) -> float:
    from scipy.stats import t

    values = np.asarray(values, dtype=float)
    return t.ppf(0.975, len(values) - 1) * values.std(ddof=1) / math.sqrt(len(values))


def test_interval_matches_the_formula():
    mean, half = report.interval([1.0, 2.0, 3.0])
    from scipy.stats import t

    assert mean == pytest.approx(2.0)
    assert half == pytest.approx(t.ppf(0.975, 2) * 1.0 / math.sqrt(3))  # sd of 1, 2, 3 is 1
    assert half == pytest.approx(2.4841377, rel=1e-6)
    assert report.interval([4.5]) == (4.5, None)
    assert report.interval([2.0, 2.0]) == (2.0, 0.0)
    with pytest.raises(ValueError):
        report.interval([])


def test_display_names_and_grouping(results):
    assert report.display_name("ni-wl-rm-kd") == "NI-WL-RM-KD"
    assert report.display_name("offline") == "IID-Offline"
    assert report.display_name("custom") == "custom"
    groups = report.group_cells(results)
    assert list(groups) == ORDER
    assert [len(v) for v in groups.values()] == [2, 1, 2, 1, 1, 1]
    assert {r["cell"]["seed"] for r in groups[("er", 48)]} == {0, 1}


def test_table2_rows(results):
    rows = report.table2(results)
    assert [(r["method"], r["buffer"]) for r in rows] == ORDER
    assert [r["name"] for r in rows] == ["Fine-tune", "IID-Offline", "ER", "NI-WL", "ER", "custom"]
    fine = rows[0]
    runs = report.group_cells(results)[("finetune", 0)]
    for test in ("plain", "rotated"):
        mal = [r["metrics"][test]["mean_average_loss"] for r in runs]
        forgetting = [r["metrics"][test]["average_forgetting"] for r in runs]
        assert fine[f"mal_{test}_mean"] == pytest.approx(np.mean(mal))
        assert fine[f"mal_{test}_half"] == pytest.approx(t_half(mal))
        assert fine[f"f_{test}_mean"] == pytest.approx(np.mean(forgetting))
        assert fine[f"f_{test}_half"] == pytest.approx(t_half(forgetting), abs=1e-12)
    # the hand-made R of seed s: L = [1.2, 1.275, 1.35] + s/100 -> mAL 1.275 + s/100, F 0.075
    assert fine["mal_plain_mean"] == pytest.approx(1.28)
    assert fine["f_plain_mean"] == pytest.approx(0.075)
    assert fine["mal_rotated_mean"] == pytest.approx(1.78)
    assert fine["runs"] == 2 and fine["buffer_share"] == 0.0
    assert fine["wall_seconds"] == pytest.approx(np.mean([91.2, 101.2]))
    er48 = rows[2]
    assert er48["buffer_share"] == pytest.approx(48 / 720)
    assert rows[4]["buffer_share"] == pytest.approx(192 / 720)
    offline = rows[1]
    assert offline["runs"] == 1 and offline["mal_plain_half"] is None


def test_table3_rows(results):
    rows = report.table3(results)
    assert [(r["method"], r["buffer"]) for r in rows] == ORDER
    er48 = rows[2]
    assert er48["test_plain_mean"] == pytest.approx(1.105)
    assert er48["test_plain_half"] == pytest.approx(t_half([1.1, 1.11]))
    assert er48["train_rotated_mean"] == pytest.approx(np.mean([1.5, 1.52]))


def test_table3_puts_the_wrist_terms_beside_the_papers_l(results, tmp_path):
    with_wrist = []
    for r in results:
        r = json.loads(json.dumps(r))
        r["table3"].update({f"{k}_wrist": 0.25 + 0.5 * r["cell"]["seed"] for k in report.TABLE3_FIELDS})
        with_wrist.append(r)
    er48 = report.table3(with_wrist)[2]
    assert er48["test_plain_wrist_mean"] == pytest.approx(0.5)  # seeds 0 and 1: (0.25 + 0.75) / 2
    assert er48["test_plain_mean"] == pytest.approx(1.105)  # L itself untouched
    report.write_tables(with_wrist, tmp_path)
    header = next(l for l in (tmp_path / "table3.md").read_text().splitlines() if l.startswith("| method"))
    assert "| test | test wrist |" in header and "| train rotated | train rotated wrist |" in header
    assert "paper's" in (tmp_path / "table3.md").read_text()
    # cells written before the units have no wrist terms: no such columns
    report.write_tables(results, tmp_path)
    assert "wrist" not in (tmp_path / "table3.md").read_text()


def test_markdown_intervals_buffers_and_header(results, tmp_path):
    paths = report.write_tables(results, tmp_path)
    assert sorted(p.name for p in paths) == ["table2.csv", "table2.md", "table3.csv", "table3.md", "wall_time.csv"]
    text = (tmp_path / "table2.md").read_text()
    lines = {line.split(" | ")[0].lstrip("| "): line for line in text.splitlines() if line.startswith("| ")}
    rows = report.table2(results)
    fine = rows[0]
    assert f"{fine['mal_plain_mean']:.3f} ± {fine['mal_plain_half']:.3f}" in lines["Fine-tune"]
    assert "| 1.280 ± 0.064 |" in lines["Fine-tune"]  # 12.706 * 0.00707
    assert "| — |" in lines["Fine-tune"]
    assert "| 48 (6.7%) |" in text and "| 192 (26.7%) |" in text
    offline = [line for line in text.splitlines() if line.startswith("| IID-Offline")][0]
    assert "±" not in offline  # one run: the value alone
    assert "95%" in text and "seeds × orders" in text and "Student" in text
    # the method column in table order
    names = [line.split(" | ")[0].lstrip("| ") for line in text.splitlines()[text.splitlines().index(
        next(l for l in text.splitlines() if l.startswith("| method"))) + 2:]]
    assert names == ["Fine-tune", "IID-Offline", "ER", "NI-WL", "ER", "custom"]
    three = (tmp_path / "table3.md").read_text()
    er48 = report.table3(results)[2]
    assert f"{er48['test_plain_mean']:.3f} ± {er48['test_plain_half']:.3f}" in three


def test_header_counts_uniform_runs(tmp_path):
    results = [make_result(m, b, s, o) for m, b in (("finetune", 0), ("er", 48)) for s in (0, 1) for o in (0, 1, 2)]
    report.write_tables(results, tmp_path)
    text = (tmp_path / "table2.md").read_text()
    assert "over N = 6 runs (seeds × orders: 2 seeds × 3 orders)" in text


def test_csv_parses_back(results, tmp_path):
    report.write_tables(results, tmp_path)
    rows = report.table2(results)
    with open(tmp_path / "table2.csv", newline="") as f:
        back = list(csv.DictReader(f))
    assert len(back) == len(rows)
    assert [(r["method"], int(r["buffer"])) for r in back] == ORDER
    for want, got in zip(rows, back):
        for key in ("mal_plain", "f_plain", "mal_rotated", "f_rotated"):
            assert float(got[f"{key}_mean"]) == want[f"{key}_mean"]  # exact: floats written in full
            if want[f"{key}_half"] is None:
                assert got[f"{key}_half"] == ""
            else:
                assert float(got[f"{key}_half"]) == want[f"{key}_half"]
        assert int(got["runs"]) == want["runs"]
        assert float(got["buffer_share"]) == want["buffer_share"]
        assert float(got["wall_seconds"]) == want["wall_seconds"]
    with open(tmp_path / "table3.csv", newline="") as f:
        three = list(csv.DictReader(f))
    assert float(three[2]["test_plain_mean"]) == report.table3(results)[2]["test_plain_mean"]
    with open(tmp_path / "wall_time.csv", newline="") as f:
        wall = list(csv.DictReader(f))
    assert list(wall[0]) == ["method", "buffer", "runs", "wall_seconds_mean"]
    assert [(w["method"], int(w["buffer"]), int(w["runs"])) for w in wall] == [
        (m, b, n) for (m, b), n in zip(ORDER, [2, 1, 2, 1, 1, 1])]
    assert float(wall[0]["wall_seconds_mean"]) == pytest.approx(96.2)


def test_loss_matrices(results, tmp_path):
    paths = report.write_loss_matrices(results, tmp_path)
    assert [p.name for p in paths] == ["loss_matrices.json", "loss_matrices.csv"]
    matrices = json.loads((tmp_path / "loss_matrices.json").read_text())
    assert set(matrices) == {r["key"] for r in results}
    first = results[0]
    assert matrices[first["key"]] == {"cell": first["cell"], "objects": OBJECTS, "R": first["R"]}
    with open(tmp_path / "loss_matrices.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0]) == ["key", "method", "buffer", "seed", "order", "test", "i", "j", "loss"]
    counts = {}
    for row in rows:
        counts[(row["key"], row["test"])] = counts.get((row["key"], row["test"]), 0) + 1
        assert int(row["j"]) <= int(row["i"])
        by_key = next(r for r in results if r["key"] == row["key"])
        assert float(row["loss"]) == by_key["R"][row["test"]][int(row["i"])][int(row["j"])]
        assert row["method"] == by_key["cell"]["method"] and int(row["buffer"]) == by_key["cell"]["buffer"]
    assert counts == {(r["key"], t): N * (N + 1) // 2 for r in results for t in ("plain", "rotated")}


def test_plots_are_images(results, tmp_path):
    import matplotlib.image

    paths = report.plot_curves(results, tmp_path)
    assert [p.name for p in paths] == ["average_loss.png", "average_loss_rotated.png", "forgetting.png",
                                       "forgetting_rotated.png"]
    for path in paths:
        image = matplotlib.image.imread(path)
        assert image.ndim == 3 and image.shape[0] > 100 and image.shape[1] > 200 and image.shape[2] in (3, 4)
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary left
    assert report.plot_curves([], tmp_path / "none") == []


def test_plot_without_buffers(tmp_path):
    paths = report.plot_curves([make_result("finetune", 0, 0)], tmp_path)
    assert len(paths) == 4 and all(p.exists() for p in paths)


def test_table45_only_with_simulation(results, tmp_path):
    assert report.table45(results) == []
    report.write_tables(results, tmp_path)
    assert not (tmp_path / "table45.md").exists() and not (tmp_path / "table45.csv").exists()

    simulated = results + [make_result("er", 48, 2, base=0.9, simulation=simulation(0.8)),
                           make_result("er", 48, 3, base=0.9, simulation=simulation(0.6)),
                           make_result("finetune", 0, 2, simulation=simulation(0.5))]
    rows = report.table45(simulated)
    assert [(r["method"], r["buffer"], r["runs"]) for r in rows] == [("finetune", 0, 1), ("er", 48, 2)]
    er = rows[1]
    assert er["seen_success_mean"] == pytest.approx(0.7)
    assert er["seen_success_half"] == pytest.approx(t_half([0.8, 0.6]))
    assert er["unseen_success_mean"] == pytest.approx(0.35)
    assert er["seen_paper_mean"] == pytest.approx(0.9)
    assert er["seen_depth_mean"] == pytest.approx(0.4) and er["seen_volume_mean"] == pytest.approx(1.5)
    paths = report.write_tables(simulated, tmp_path)
    assert {"table45.md", "table45.csv"} <= {p.name for p in paths}
    text = (tmp_path / "table45.md").read_text()
    assert f"70.0 ± {100 * t_half([0.8, 0.6]):.1f}%" in text
    assert "paper reading" in text
    assert "each row's runs" in text and "2 seeds × 1 order " in text  # the simulated cells only
    with open(tmp_path / "table45.csv", newline="") as f:
        back = list(csv.DictReader(f))
    assert float(back[1]["seen_success_mean"]) == er["seen_success_mean"]
    assert er["seen_refined_success_mean"] is None and "n/a" in text  # simulated before refined grasps were judged


def test_table45_refined_beside_own(results):
    def with_refined(rate, refined):
        parts = simulation(rate)
        parts.update({f"{k}_refined": {**v, "success_rate": refined} for k, v in list(parts.items())})
        return parts

    cells = [make_result("er", 48, 2, simulation=with_refined(0.2, 0.9)),
             make_result("er", 48, 3, simulation=with_refined(0.4, 0.5)),
             make_result("ni-wl-rm-kd", 48, 2, simulation=simulation(0.3))]  # an older cell: own grasps only
    rows = {r["method"]: r for r in report.table45(cells)}
    assert rows["er"]["seen_success_mean"] == pytest.approx(0.3)
    assert rows["er"]["seen_refined_success_mean"] == pytest.approx(0.7)
    assert rows["er"]["seen_refined_success_half"] == pytest.approx(t_half([0.9, 0.5]))
    assert rows["er"]["unseen_refined_paper_mean"] == pytest.approx(0.5)  # (0.2 + 0.2 + 0.4 + 0.2) / 2, kept from own
    assert rows["ni-wl-rm-kd"]["seen_refined_success_mean"] is None
    text = report._table45_markdown(cells, list(rows.values()))
    assert "seen refined SR" in text and f"70.0 ± {100 * t_half([0.9, 0.5]):.1f}%" in text


def test_write_report(results, tmp_path):
    paths = report.write_report(results, tmp_path)
    names = {p.name for p in paths}
    assert names == {"table2.md", "table2.csv", "table3.md", "table3.csv", "wall_time.csv", "loss_matrices.json",
                     "loss_matrices.csv", "average_loss.png", "average_loss_rotated.png", "forgetting.png",
                     "forgetting_rotated.png"}
    assert all(p.exists() for p in paths)
    for r in results:
        (tmp_path / "cells" / r["key"]).mkdir(parents=True)
        (tmp_path / "cells" / r["key"] / "result.json").write_text(json.dumps(r))
    loaded = report.load_results(tmp_path)
    assert [(r["cell"]["method"], r["cell"]["buffer"]) for r in loaded][:3] == [("finetune", 0)] * 2 + [("offline", 0)]
    with pytest.raises(InputError):
        report.write_report([], tmp_path)


def test_markdown_helper():
    rows = [{"name": "a|b", "x": 1.5, "n": None}, {"name": "c", "x": 2.0, "n": 3}]
    text = report.markdown(rows, [("name", "name"), ("twice", lambda row: f"{2 * row['x']:.1f}"), ("n", "n")])
    assert text.splitlines() == ["| name | twice | n |", "|---|---|---|", "| a\\|b | 3.0 |  |", "| c | 4.0 | 3 |"]

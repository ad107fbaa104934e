"""The paper's continual-learning claims checked on a `nicag bench` folder.

    python benchmarks/cl_claims.py BENCH_DIR [BENCH_DIR ...] [--buffer N]

Prints Table 2 (mAL and F, test sets without and with rotation, mean and 95% interval
over the seeds and orders of the folders' cells together; a cell found in two folders is
refused) beside the paper's figures at its smallest buffer
(1K), then each claim with the numbers and whether it reproduced:

1. NI-WL-RM-KD's mAL is below ER's and ER-RM's at the smallest buffer;
2. its forgetting is far below Fine-tune's, EWC's and SI's (the paper: 87-91% less);
3. it stays close to IID-Offline (the goal here: mAL within 10%; the paper: 43% above).
Also both rankings of the methods by mAL. Losses are in the paper's units (nicag.losses:
DVGG's vertex, joint and KL terms, lengths in decimetres), so the figures can be read
against the paper's; the data, the model's size and the stream differ, so orderings and
ratios are the claims, not the raw numbers.
"""

from __future__ import annotations

import argparse

import numpy as np

# Table 2 of the paper: (mAL, F) on test sets without rotation, (mAL, F) with rotation
PAPER_1K = {
    "finetune": (7.889, 1.368, 7.924, 1.284), "offline": (3.470, None, 3.520, None),
    "ewc": (8.199, 1.712, 8.209, 1.754), "si": (7.657, 1.344, 7.686, 1.382),
    "er": (10.723, 1.843, 10.554, 1.749), "er-rm": (5.132, 0.285, 5.169, 0.284),
    "ni-wl": (5.630, 0.175, 5.543, 0.175), "ni-wl-rd": (5.255, 0.215, 5.243, 0.208),
    "ni-wl-rm": (5.100, 0.198, 5.089, 0.192), "ni-wl-rm-kd": (4.950, 0.169, 5.066, 0.194),
}


# Table 2 of the paper at 5K: mAL on test sets without rotation
PAPER_5K_MAL = {"er": 5.094, "er-rm": 5.077, "ni-wl": 5.144, "ni-wl-rd": 4.768, "ni-wl-rm": 4.855, "ni-wl-rm-kd": 4.490}


def _paired(results, method: str, other: str, buffer: int, key: str = "mean_average_loss", view: str = "plain"):
    """[(method's, other's)] figures of the runs (seed, order) both have, at `buffer` (0 for
    a method without one)."""
    def by_run(name):
        return {(r["cell"]["seed"], r["cell"]["order"]): r["metrics"][view][key] for r in results
                if r["cell"]["method"] == name and r["cell"]["buffer"] in (0, buffer)}

    mine, theirs = by_run(method), by_run(other)
    return [(mine[k], theirs[k]) for k in sorted(mine) if k in theirs]


def _fmt(mean, half, digits=2) -> str:
    if mean is None:
        return "—"
    return f"{mean:.{digits}f}" + ("" if half is None else f" ± {half:.{digits}f}")


def main() -> None:
    from nicag.cl.report import display_name, load_results, table2

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("bench", nargs="+", help="nicag bench folders (their cells taken together)")
    parser.add_argument("--buffer", type=int, help="the buffer size to check (default: the smallest in the folders)")
    args = parser.parse_args()
    results, where = [], {}
    for folder in args.bench:
        for result in load_results(folder):
            if result["key"] in where:
                raise SystemExit(f"cell {result['key']} is in both {where[result['key']]} and {folder}")
            where[result["key"]] = folder
            results.append(result)
    args.bench = ", ".join(args.bench)
    rows = table2(results)
    buffers = sorted({r["buffer"] for r in rows if r["buffer"]})
    buffer = args.buffer or (buffers[0] if buffers else 0)
    chosen = {r["method"]: r for r in rows if r["buffer"] in (0, buffer)}
    runs = sorted({r["runs"] for r in chosen.values()})
    print(f"{args.bench}: buffer {buffer} grasps, {'/'.join(map(str, runs))} runs per method (seeds x orders)\n")
    print(f"| method | mAL | F | mAL rot. | F rot. | paper mAL (1K) | paper F (1K) |")
    print("|---|---|---|---|---|---|---|")
    for method, row in chosen.items():
        paper = PAPER_1K.get(method, (None,) * 4)
        print(f"| {display_name(method)} | {_fmt(row['mal_plain_mean'], row['mal_plain_half'])} | "
              f"{_fmt(row['f_plain_mean'], row['f_plain_half'])} | {_fmt(row['mal_rotated_mean'], row['mal_rotated_half'])} | "
              f"{_fmt(row['f_rotated_mean'], row['f_rotated_half'])} | {_fmt(paper[0], None, 3)} | {_fmt(paper[1], None, 3)} |")
    mal = {m: r["mal_plain_mean"] for m, r in chosen.items()}
    forgetting = {m: r["f_plain_mean"] for m, r in chosen.items()}
    kd = "ni-wl-rm-kd"
    print()
    if kd not in mal:
        print("NI-WL-RM-KD is not in the folder: no claim to check")
        return
    for other in ("er", "er-rm"):
        if other in mal:
            verdict = "reproduced" if mal[kd] < mal[other] else "NOT reproduced"
            pairs = _paired(results, kd, other, buffer)
            print(f"claim 1: mAL NI-WL-RM-KD {mal[kd]:.2f} < {display_name(other)} {mal[other]:.2f}: {verdict} "
                  f"({100 * (1 - mal[kd] / mal[other]):.1f}% lower; paper {100 * (1 - 4.950 / PAPER_1K[other][0]):.1f}%); "
                  f"lower in {sum(a < b for a, b in pairs)} of {len(pairs)} runs: "
                  + ", ".join(f"{a:.2f} / {b:.2f}" for a, b in pairs))
    rotated_f = {m: r["f_rotated_mean"] for m, r in chosen.items()}
    for view, figures in (("plain", forgetting), ("rotated", rotated_f)):
        for other in ("finetune", "ewc", "si"):
            if other in figures and figures[other] > 0:
                cut = 100 * (1 - figures[kd] / figures[other])
                column = 1 if view == "plain" else 3
                paper = 100 * (1 - PAPER_1K[kd][column] / PAPER_1K[other][column])
                print(f"claim 2 ({view} test sets): F NI-WL-RM-KD {figures[kd]:.3f} vs {display_name(other)} "
                      f"{figures[other]:.3f}: {cut:.1f}% less (paper {paper:.1f}%): "
                      f"{'reproduced' if cut >= 80 else 'NOT reproduced'} (reproduced means at least 80% less)")
    if "offline" in mal:
        above = 100 * (mal[kd] / mal["offline"] - 1)
        print(f"claim 3: mAL NI-WL-RM-KD {mal[kd]:.2f} vs IID-Offline {mal['offline']:.2f}: {above:+.1f}% "
              f"(goal within 10%: {'met' if above <= 10 else 'NOT met'}; paper +{100 * (4.950 / 3.470 - 1):.1f}%); "
              f"per run: " + ", ".join(f"{100 * (a / b - 1):+.1f}%" for a, b in _paired(results, kd, "offline", buffer)))
    ours = sorted(mal, key=mal.get)
    theirs = sorted((m for m in ours if m in PAPER_1K), key=lambda m: PAPER_1K[m][0])
    print("ranking by mAL here:  " + " < ".join(display_name(m) for m in ours))
    print("ranking in the paper: " + " < ".join(display_name(m) for m in theirs))
    pairs = [(a, b) for i, a in enumerate(theirs) for b in theirs[i + 1:]]
    agree = sum((mal[a] < mal[b]) for a, b in pairs)
    print(f"pairs ordered as in the paper: {agree} of {len(pairs)}")
    if len(buffers) > 1:
        print(f"\nevery buffer ({', '.join(map(str, buffers))} grasps), mAL without rotation; the paper's at 1K and 5K:")
        print("| method | buffer | runs | mAL | F | mAL rot. | F rot. | final L | paper mAL 1K | paper mAL 5K |")
        print("|---|---|---|---|---|---|---|---|---|---|")
        for row in sorted(rows, key=lambda r: (r["buffer"] > 0, r["buffer"])):
            m = row["method"]
            final = [r["metrics"]["plain"]["final_average_loss"] for r in results
                     if r["cell"]["method"] == m and r["cell"]["buffer"] == row["buffer"]]
            print(f"| {display_name(m)} | {row['buffer'] or '—'} | {row['runs']} | "
                  f"{_fmt(row['mal_plain_mean'], row['mal_plain_half'])} | {_fmt(row['f_plain_mean'], row['f_plain_half'])} | "
                  f"{_fmt(row['mal_rotated_mean'], row['mal_rotated_half'])} | "
                  f"{_fmt(row['f_rotated_mean'], row['f_rotated_half'])} | {np.mean(final):.1f} | "
                  f"{_fmt(PAPER_1K.get(m, (None,))[0], None, 3)} | {_fmt(PAPER_5K_MAL.get(m), None, 3)} |")


if __name__ == "__main__":
    main()

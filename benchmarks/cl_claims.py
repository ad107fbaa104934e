"""The paper's continual-learning claims checked on a `nicag bench` folder.

    python benchmarks/cl_claims.py BENCH_DIR [--buffer N]

Prints Table 2 (mAL and F, test sets without and with rotation, mean and 95% interval
over the folder's seeds and orders) beside the paper's figures at its smallest buffer
(1K), then each claim with the numbers and whether it reproduced:

1. NI-WL-RM-KD's mAL is below ER's and ER-RM's at the smallest buffer;
2. its forgetting is far below Fine-tune's, EWC's and SI's (the paper: 87-91% less);
3. it stays close to IID-Offline (the goal here: mAL within 10%; the paper: 43% above).
Also both rankings of the methods by mAL. Losses are in nicag's units, not the paper's:
compare orderings and ratios, never the raw numbers.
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


def _fmt(mean, half, digits=2) -> str:
    if mean is None:
        return "—"
    return f"{mean:.{digits}f}" + ("" if half is None else f" ± {half:.{digits}f}")


def main() -> None:
    from nicag.cl.report import display_name, load_results, table2

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("bench", help="a nicag bench folder")
    parser.add_argument("--buffer", type=int, help="the buffer size to check (default: the smallest in the folder)")
    args = parser.parse_args()
    rows = table2(load_results(args.bench))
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
            print(f"claim 1: mAL NI-WL-RM-KD {mal[kd]:.2f} < {display_name(other)} {mal[other]:.2f}: {verdict} "
                  f"({100 * (1 - mal[kd] / mal[other]):.1f}% lower; paper {100 * (1 - 4.950 / PAPER_1K[other][0]):.1f}%)")
    for other in ("finetune", "ewc", "si"):
        if other in forgetting and forgetting[other] > 0:
            cut = 100 * (1 - forgetting[kd] / forgetting[other])
            paper = 100 * (1 - 0.169 / PAPER_1K[other][1])
            print(f"claim 2: F NI-WL-RM-KD {forgetting[kd]:.3f} vs {display_name(other)} {forgetting[other]:.3f}: "
                  f"{cut:.1f}% less (paper {paper:.1f}%): {'reproduced' if cut >= 80 else 'NOT reproduced'} "
                  f"(reproduced means at least 80% less)")
    if "offline" in mal:
        above = 100 * (mal[kd] / mal["offline"] - 1)
        print(f"claim 3: mAL NI-WL-RM-KD {mal[kd]:.2f} vs IID-Offline {mal['offline']:.2f}: {above:+.1f}% "
              f"(goal within 10%: {'met' if above <= 10 else 'NOT met'}; paper +{100 * (4.950 / 3.470 - 1):.1f}%)")
    ours = sorted(mal, key=mal.get)
    theirs = sorted((m for m in ours if m in PAPER_1K), key=lambda m: PAPER_1K[m][0])
    print("ranking by mAL here:  " + " < ".join(display_name(m) for m in ours))
    print("ranking in the paper: " + " < ".join(display_name(m) for m in theirs))
    pairs = [(a, b) for i, a in enumerate(theirs) for b in theirs[i + 1:]]
    agree = sum((mal[a] < mal[b]) for a, b in pairs)
    print(f"pairs ordered as in the paper: {agree} of {len(pairs)}")


if __name__ == "__main__":
    main()

#!/usr/bin/env python3
"""Paired difference of two controllers of an evaluation run (results.json): every
(condition, seed) cell flies the same starts for every controller, so trial i of controller A
and trial i of controller B share a start. Prints, per condition and pooled, the success rates,
the mean paired difference B - A and its 95% interval (normal approximation on the paired
differences), and the discordant pairs.

    python3 scripts/paired.py runs/paper_fig9/results.json bc_v2 mbop_v2
"""
import json
import math
import sys
from collections import defaultdict


def main():
    path, a, b = sys.argv[1], sys.argv[2], sys.argv[3]
    rows = json.load(open(path))["aircraft"]
    cells = defaultdict(dict)
    for r in rows:
        cond, ctl, seed = r["group"].split("/")
        cells[(cond, seed)].setdefault(ctl, {})[r["index"]] = bool(r["success"])
    per = defaultdict(list)
    for (cond, _seed), by in sorted(cells.items()):
        if a not in by or b not in by:
            continue
        for i in sorted(set(by[a]) & set(by[b])):
            per[cond].append((by[a][i], by[b][i]))
    per["pooled"] = [p for c in list(per) for p in per[c]]
    print(f"{'condition':14} {'n':>5} {a:>9} {b:>9} {'diff':>7} {'95% interval':>17} {'b_only':>6} {'a_only':>6}")
    for cond, pairs in per.items():
        n = len(pairs)
        if n == 0:
            continue
        d = [int(y) - int(x) for x, y in pairs]
        m = sum(d) / n
        var = sum((v - m) ** 2 for v in d) / max(n - 1, 1)
        h = 1.96 * math.sqrt(var / n)
        ra = sum(x for x, _ in pairs) / n
        rb = sum(y for _, y in pairs) / n
        b_only = sum(1 for x, y in pairs if y and not x)
        a_only = sum(1 for x, y in pairs if x and not y)
        print(f"{cond:14} {n:5} {100*ra:8.1f}% {100*rb:8.1f}% {100*m:+6.1f}% {100*(m-h):+7.1f}…{100*(m+h):+5.1f}% {b_only:6} {a_only:6}")


if __name__ == "__main__":
    main()

"""The three speed figures of issue 11 item 2 from one `make bench` run, with their targets.

    .venv/bin/python bench/bench_summary.py --empc build/bench/empc.json --mpqp build/bench/mpqp.json

Reads the JSON written in the same run by bench/bench_empc.py (ours vs PPOPT on the same condensed
QP) and bench/bench_mpqp.py (ours vs a baseline revision of the solver, partitions compared) and
prints, in CPU seconds of the solving process (one BLAS thread; wall time on a shared machine
means little): the Appendix B one-axis partition at N = 50 and N = 89 against their targets
(<= 15 s, <= 45 s) with the ratio to the baseline measured beside it, and the PPOPT ratio at
N = 10 against its target (>= 100x). A missing figure is printed as missing; exit status 1 when
a figure is missing or its partition differs from the baseline's (the targets themselves are
reported, not enforced: timings depend on the machine's load).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

TARGET_CPU = {50: 15.0, 89: 45.0}     # s, issue 11 item 2
PPOPT_HORIZON, PPOPT_TARGET = 10, 100.0


def _load(path):
    p = Path(path)
    return json.loads(p.read_text()) if p.is_file() else None


def mpqp_lines(records):
    """(lines, ok) for the N = 50 / 89 figures."""
    lines, ok = [], True
    by_n = {r["N"]: r for r in records or []}
    for N, target in TARGET_CPU.items():
        r = by_n.get(N)
        if r is None:
            lines.append(f"  N = {N:3d}: missing (bench/bench_mpqp.py --horizons 50,89)")
            ok = False
            continue
        same = r["same_partition"]
        ok &= same
        lines.append(f"  N = {N:3d}: {r['ours_cpu']:7.2f} s CPU (target <= {target:.0f} s: "
                     f"{'met' if r['ours_cpu'] <= target else 'NOT met'}); baseline {r['baseline']} "
                     f"{r['base_cpu']:7.2f} s in the same run, {r['base_cpu'] / r['ours_cpu']:.2f}x; "
                     f"regions {r['regions'][1]}, same partition as the baseline: {same}")
    return lines, ok


def ppopt_line(rows):
    """(line, ok) for the PPOPT ratio at N = 10."""
    r = next((r for r in rows or [] if r["N"] == PPOPT_HORIZON), None)
    if r is None or r["ppopt"].get("status") != "ok" or r["ours"].get("status") != "ok":
        status = "missing" if r is None else r["ppopt"].get("status")
        return f"  N = {PPOPT_HORIZON:3d}: PPOPT ratio {status} (make bench-empc)", False
    o, p = r["ours"], r["ppopt"]
    ratio = p["cpu"] / o["cpu"]
    return (f"  N = {PPOPT_HORIZON:3d}: PPOPT {p['cpu']:.1f} s / ours {o['cpu']:.2f} s CPU = {ratio:.0f}x "
            f"(target >= {PPOPT_TARGET:.0f}x: {'met' if ratio >= PPOPT_TARGET else 'NOT met'}); regions "
            f"{o['regions']} / {p['regions']}, holes {o['holes']} / {p['holes']}"), True


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--empc", default="build/bench/empc.json")
    ap.add_argument("--mpqp", default="build/bench/mpqp.json")
    args = ap.parse_args(argv)
    lines, ok = mpqp_lines(_load(args.mpqp))
    line, ok_p = ppopt_line(_load(args.empc))
    print("\nissue 11 item 2, mpQP speed (Appendix B one-axis eMPC, CPU s of the solving process, "
          "one BLAS thread, this run):")
    print("\n".join(lines + [line]))
    return 0 if ok and ok_p else 1


if __name__ == "__main__":
    sys.exit(main())

"""Controller step and QP layer against fair raw baselines: the README's tables, one command.

    PYTHONPATH=src .venv/bin/python benchmarks/bench_controller.py \\
        [--reps 30] [--quick] [--out out/bench_controller.json]

Runs ``lossympc bench`` (:func:`lossympc.bench.run_bench`, written to ``--out``) and
``benchmarks/bench_qp.py`` (written beside it as ``*_qp.json``) and prints both Markdown
tables of benchmarks/README.md ("Controller step" and "QP backend").
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

import bench_qp  # noqa: E402

from lossympc.bench import run_bench, summary_lines  # noqa: E402


def _cell(s: dict[str, Any]) -> str:
    return f"{s['median_us']:.1f} [{s['q25_us']:.1f}–{s['q75_us']:.1f}]"


def markdown(res: dict[str, Any]) -> str:
    """Controller-step table: medians [IQR] in µs, ratios, overhead, first-input agreement."""
    has_c = all("daqp_c_warm" in c["contenders"] for c in res["cases"])
    has_sp = all("osqp_sparse_warm" in c["contenders"] for c in res["cases"])
    cols = ["ours", "daqp_warm", *(["daqp_c_warm"] if has_c else []), "daqp_solver_only",
            "daqp_cold", "osqp_warm", *(["osqp_sparse_warm"] if has_sp else [])]  # fmt: skip
    head = ["case", "n_z", "DAQP bounds + rows", *cols, "ours / daqp_warm",
            *(["ours / daqp_c_warm"] if has_c else []),
            "ours / daqp_cold", "ours / osqp_warm", "overhead vs daqp_warm",
            "ū₀ = daqp_warm's (1e-6)", "osqp_warm u₀ within 1e-6",
            *(["osqp_sparse_warm u₀ within 1e-6"] if has_sp else [])]  # fmt: skip
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for c in res["cases"]:
        st, r, fi = c["contenders"], c["ratio"], c["first_input"]
        rc = f" | {r['daqp_c_warm']:.2f}" if has_c else ""
        lines.append(
            f"| {c['name']} | {c['qp']['n_z']} | {c['qp']['simple_bounds']} + "
            f"{c['qp']['solver_rows']} | " + " | ".join(_cell(st[k]) for k in cols)
            + f" | **{r['daqp_warm']:.2f}**{rc} | {r['daqp_cold']:.2f} | {r['osqp_warm']:.3f} | "
            f"**{c['overhead_us']:.1f} µs** | {100 * fi['daqp_warm']['fraction_within']:.0f} % "
            f"(worst {fi['daqp_warm']['worst']:.0e}) | "
            f"{100 * fi['osqp_warm']['fraction_within']:.0f} % (worst "
            f"{fi['osqp_warm']['worst']:.1e}) |"
            + (f" {100 * fi['osqp_sparse_warm']['fraction_within']:.0f} % (worst "
               f"{fi['osqp_sparse_warm']['worst']:.1e}) |" if has_sp else "")
        )
    m = res["machine"]
    lines.append("")
    lines.append(
        f"thesis-ch2 episodes per second, one core: {res['episodes_per_s']:.0f}. "
        f"{res['reps']} interleaved repetitions (the slow baselines: "
        f"{max(2, res['reps'] // 5)}); load average {m['load_avg_before'][0]:.1f} → "
        f"{m['load_avg_after'][0]:.1f} on {m['cpus']} CPUs."
    )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=30, help="interleaved repetitions")
    ap.add_argument("--quick", action="store_true", help="short runs")
    ap.add_argument("--out", default="out/bench_controller.json", help="JSON results")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    res = run_bench(quick=args.quick, reps=3 if args.quick else args.reps)
    out.write_text(json.dumps(res, indent=1))
    qp = bench_qp.run(reps=max(3, args.reps // 2), quick=args.quick)
    out.with_name(out.stem + "_qp.json").write_text(json.dumps(qp, indent=1))
    print("\n".join(summary_lines(res)))
    print("\n## Controller step\n")
    print(markdown(res))
    print("\n## QP backend\n")
    print(bench_qp.markdown(qp))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

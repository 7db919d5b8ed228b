"""Benchmarks of the co-design optimiser (issue 7); prints figures, asserts nothing.

1. Sample efficiency: for each terrain, method and seed, a full run of ``--trials`` trials; prints
   the median (and min/max) over seeds of the best objective found, per method and terrain, and
   whether BO's median beats both baselines'.
2. Overhead: for each BO run, its wall time against the summed trial CPU time divided by the
   workers (target at most 1.3x) and the summed trial wall time divided by the workers, plus the
   optimiser's own time (summed suggestion time) and the wall time itself (target: under 3 min per
   terrain on a 2-core machine).

The machine may be shared and noisy: compare figures of one invocation. Examples::

    # the full benchmark (3 seeds x 3 methods x 100 trials x 2 terrains): ~30 min on 2 cores
    .venv/bin/python benchmarks/bench_optimizer.py --terrains flat stairs --seeds 0 1 2 --trials 100
    # overhead only: one 100-trial BO run per terrain
    .venv/bin/python benchmarks/bench_optimizer.py --methods bo --seeds 0 --terrains flat stairs
    # the optimiser alone on the synthetic Hartmann-6 objective (no MuJoCo)
    .venv/bin/python benchmarks/bench_optimizer.py --evaluator offboard.opt.synthetic:hartmann_trial \\
        --terrains synthetic --seeds 0 1 2 --trials 60
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from offboard.opt.executors import default_workers  # noqa: E402
from offboard.opt.study import DEFAULT_EVALUATOR, StudyConfig, run_study  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--terrains", nargs="+", default=["flat", "stairs"])
    ap.add_argument("--methods", nargs="+", default=["bo", "random", "cmaes"], choices=["bo", "random", "cmaes"])
    ap.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    ap.add_argument("--trials", type=int, default=100)
    ap.add_argument("--objective", default="efficiency", choices=["efficiency", "speed"])
    ap.add_argument("--workers", type=int, default=None, help="default: one per core")
    ap.add_argument("--duration", type=float, default=10.0, help="simulated seconds per trial")
    ap.add_argument("--evaluator", default=DEFAULT_EVALUATOR)
    ap.add_argument("--out", default=None, help="keep the run folders here (default: a temporary folder)")
    ap.add_argument("--json", default=None, help="also write every run's figures to this JSON file")
    args = ap.parse_args(argv)

    workers = args.workers or default_workers()
    base = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="bench_opt_"))
    print(f"# bench_optimizer: {args.trials} trials, objective {args.objective}, terrains {args.terrains}, "
          f"methods {args.methods}, seeds {args.seeds}, {workers} worker(s), evaluator {args.evaluator}")
    print(f"# machine: {default_workers()} core(s); run folders under {base}")
    runs = []
    started = time.perf_counter()
    for terrain in args.terrains:
        for method in args.methods:
            for seed in args.seeds:
                out = base / f"{terrain}-{method}-seed{seed}"
                if out.exists():
                    shutil.rmtree(out)
                config = StudyConfig(terrain=terrain, objective=args.objective, method=method, trials=args.trials,
                                     seed=seed, duration_s=args.duration, evaluator=args.evaluator)
                result = run_study(config, out, workers=workers, show_progress=False, export=False)
                ok = [r for r in result.records if r.ok]
                best = max((r.objective[0] for r in ok), default=float("nan"))
                cpu = sum(r.cpu_s for r in result.records)
                trial_wall = sum(r.wall_s for r in result.records)
                # Each suggestion call's time is stamped on every trial it proposed; count it once.
                calls = {}
                for r in result.records:
                    p = r.proposal
                    calls[(p.get("kind"), p.get("q"), p.get("suggest_s"))] = (p.get("suggest_s", 0.0),
                                                                               p.get("suggest_cpu_s", 0.0))
                suggest_s = sum(v[0] for v in calls.values())
                suggest_cpu_s = sum(v[1] for v in calls.values())
                wall = result.engine.wall_s
                row = {"terrain": terrain, "method": method, "seed": seed, "best": best,
                       "failed": len(result.records) - len(ok), "fell": sum(1 for r in result.records if r.fell),
                       "wall_s": wall, "trial_cpu_s": cpu, "trial_wall_s": trial_wall, "suggest_s": suggest_s,
                       "suggest_cpu_s": suggest_cpu_s,
                       "workers": workers,
                       "nominal": (result.nominal_metrics or {}).get(config.objective_spec.metrics[0])}
                runs.append(row)
                print(f"{terrain:8s} {method:6s} seed {seed}: best {best:.5g}, wall {wall:6.1f} s, "
                      f"trial CPU {cpu:6.1f} s, trial wall {trial_wall:6.1f} s, optimiser {suggest_s:5.1f} s "
                      f"({suggest_cpu_s:5.1f} s CPU), "
                      f"{row['failed']} failed, {row['fell']} fell", flush=True)

    print("\n## Sample efficiency: best objective after", args.trials, "trials (median [min, max] over seeds)")
    for terrain in args.terrains:
        medians = {}
        nominal = next((r["nominal"] for r in runs if r["terrain"] == terrain and r["nominal"] is not None), None)
        line = [f"{terrain:8s}"]
        for method in args.methods:
            vals = [r["best"] for r in runs if r["terrain"] == terrain and r["method"] == method]
            medians[method] = statistics.median(vals)
            line.append(f"{method} {medians[method]:.4g} [{min(vals):.4g}, {max(vals):.4g}]")
        if nominal is not None:
            line.append(f"nominal {nominal:.4g}")
        if "bo" in medians and len(medians) > 1:
            beats = all(medians["bo"] > v for m, v in medians.items() if m != "bo")
            line.append("BO beats both" if beats else "BO does NOT beat all baselines")
        print("  " + " | ".join(line))

    bo_runs = [r for r in runs if r["method"] == "bo"]
    if bo_runs:
        print("\n## Overhead of BO runs (wall / (summed trial CPU / workers); target <= 1.3; wall target < 180 s)")
        for r in bo_runs:
            ideal_cpu = r["trial_cpu_s"] / r["workers"]
            ideal_wall = r["trial_wall_s"] / r["workers"]

            def ratio(ideal: float, wall: float = r["wall_s"]) -> str:
                return f"{wall / ideal:.2f}x" if ideal > 0.1 else "n/a"

            cpu_bound = (r["trial_cpu_s"] + r["suggest_cpu_s"]) / max(r["trial_cpu_s"], 1e-9)
            print(f"  {r['terrain']:8s} seed {r['seed']}: wall {r['wall_s']:.1f} s, CPU/workers {ideal_cpu:.1f} s "
                  f"-> {ratio(ideal_cpu)}; trial wall/workers {ideal_wall:.1f} s -> {ratio(ideal_wall)}; "
                  f"optimiser {r['suggest_s']:.1f} s wall, {r['suggest_cpu_s']:.1f} s CPU "
                  f"(CPU-bound floor on {r['workers']} core(s): {cpu_bound:.2f}x)")
    print(f"\n# total {time.perf_counter() - started:.0f} s")
    if args.json:
        Path(args.json).write_text(json.dumps(runs, indent=2))
    if not args.out:
        shutil.rmtree(base, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

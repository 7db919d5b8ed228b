"""``summary.md``: the campaign explained to a person, in the paper's terms.

Settings, the paper's table (from the studies' logs), the cross-evaluation matrix (bold: the best
on the terrain; "(own)": the design optimised for it) with the heat map, the designs' parameters
and files, and each study's trial counts and wall time.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

from offboard.opt.progress import format_duration
from shared.schema import load_design, nominal_design

from .config import STUDIES_DIR
from .heatmap import METRIC_LABELS
from .result import CampaignResult, command_line
from .sessions import SessionTotals
from .tables import matrix_markdown, paper_table_markdown, parameters_markdown, specialisation_lines


def write_summary_md(path: Path, result: CampaignResult, seeds: Mapping[str, Sequence[int]],
                     totals: SessionTotals) -> Path:
    config, matrix = result.config, result.matrix
    lines = ["# Campaign: EOP and SOP on each terrain, and the cross-evaluation", ""]
    lines += ["| setting | value |", "|---|---|",
              f"| command | `{command_line(config)}` |",
              f"| terrains | {', '.join(config.terrains)} |",
              f"| objectives | {', '.join(config.objectives)} |",
              f"| method, trials per study | {config.method}, {config.trials} |",
              f"| seed (optimiser and terrain) | {config.seed} |",
              f"| trial length | {config.duration_s:g} s |",
              f"| power model | {config.power_model} |",
              f"| evaluator | `{config.evaluator}` |",
              "| cross-evaluation seeds | " + "; ".join(f"{t}: {' '.join(str(s) for s in seeds[t])}"
                                                   for t in config.terrains) + " |",
              f"| wall time | {format_duration(totals.wall_s)} over {totals.ended} finished session(s)"
              + (f" ({totals.interrupted} interrupted session(s) not counted)" if totals.interrupted > 0
                 else "") + " |", ""]

    lines += ["## The paper's table", "",
              "Per terrain, the best trial of the efficiency optimisation (EOP) and of the speed optimisation "
              "(SOP), and the nominal MiniRHex on the same terrain and seed; the ratios are the EOP's efficiency "
              "and the SOP's speed over the nominal's. \"(fell)\": that trial tipped past 60 deg (scored as "
              "measured). Also in `summary.csv`.", ""]
    lines += paper_table_markdown(result.rows)
    lines.append("")

    label = METRIC_LABELS.get(matrix.metric, matrix.metric)
    lines += ["## Cross-evaluation", "",
              f"Each compared design and the nominal on every terrain: {label}, mean over the terrain's seeds "
              "(ratio to the nominal on the same terrain). **Bold**: best on the terrain; (own): the design "
              "optimised for that terrain. Also `crosseval.csv` (every statistic) and `crosseval_matrix.csv`.", ""]
    lines += matrix_markdown(matrix)
    lines += ["", f"Own design best on {len(matrix.specialised())} of "
              f"{sum(1 for t in matrix.terrains if matrix.own_is_best(t) is not None)} terrain(s):", ""]
    lines += specialisation_lines(matrix)
    lines += ["", "![cross-evaluation](crosseval.png)", ""]

    lines += ["## Designs", "", "Pushable design files (`rhex-codesign validate` / `push` them) and printable "
              "whegs (`whegs/NAME/`: six STL and a 3MF plate).", ""]
    files = {}
    for name, p in result.designs.items():
        files[name] = load_design(p, require_morphology=True).to_dict()
    lines += parameters_markdown(files, nominal_design().to_dict())
    lines.append("")
    for name, p in result.designs.items():
        whegs = result.out_dir / "whegs" / name
        lines.append(f"- `{p.relative_to(result.out_dir)}`" + (f", `whegs/{name}/`" if whegs.is_dir() else ""))
    lines.append("")

    lines += ["## Studies", "", "| study | trials | failed | fell | best trial | wall time (last session) | report |",
              "|---|---|---|---|---|---|---|"]
    for s in result.studies:
        failed = sum(1 for r in s.records if not r.ok)
        fell = sum(1 for r in s.records if r.fell)
        wall_s = "-" if s.wall_s is None else format_duration(s.wall_s)
        best = "-" if s.best is None else str(s.best.index)
        lines.append(f"| {s.spec.name} | {len(s.records)} | {failed} | {fell} | {best} | {wall_s} | "
                     f"`{STUDIES_DIR}/{s.spec.name}/report.md` |")
    if result.missing:
        lines += ["", "No design from: " + ", ".join(result.missing) + " (every trial failed; see their logs)."]
    lines.append("")
    lines += ["## Files", "",
              "- `summary.md` (this), `summary.csv`: the paper's table",
              "- `crosseval.csv`, `crosseval_matrix.csv`, `crosseval.png`: the cross-evaluation",
              "- `crosseval.jsonl`: every cross-evaluation cell (design, terrain, seed, metrics), append-only",
              f"- `{STUDIES_DIR}/OBJECTIVE-TERRAIN/`: each optimisation (trials.jsonl, report.md, convergence.png)",
              "- `designs/`, `whegs/`: the designs to push and print",
              "- `campaign.json` (settings, read by `--resume`), `sessions.jsonl`, `campaign_summary.json`", ""]
    path.write_text("\n".join(lines))
    return path

"""``run_campaign``: the studies, the cross-evaluation and every output, resumable.

The folder::

    campaign.json              the settings (resume checks them)
    sessions.jsonl             one line when a session starts and one when it ends (``sessions``)
    studies/OBJECTIVE-TERRAIN/ one ordinary optimisation each (``offboard.opt.study.run_study``)
    crosseval.jsonl            every finished cross-evaluation cell, appended and fsynced
    summary.md, summary.csv    the paper's table; summary.md also the matrix, designs and studies
    crosseval.csv              the matrix, one row per design and terrain, every statistic
    crosseval_matrix.csv       the matrix, designs x terrains, of the compared metric
    crosseval.png              the heat map
    designs/NAME.json          pushable design files (eop-TERRAIN, sop-TERRAIN)
    whegs/NAME/                their printable whegs (six STL, a 3MF plate)
    campaign_summary.json      all of the above for programs

On resume a finished study (every trial slot logged, its outputs written with these settings) is
left untouched, a partial one is resumed by ``run_study``, and finished cells are reused; so a
campaign killed with SIGKILL loses only what was running.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import IO, Any

from offboard.opt.executors import open_executor
from offboard.opt.runlog import json_safe, read_log
from offboard.opt.selection import best_record
from offboard.opt.study import (
    LOG_FILE,
    RUN_FILE,
    check_terrain,
    design_of,
    load_evaluator,
    nominal_settings,
    run_study,
)
from shared import json_limits
from shared.durable import atomic_write, write_json_atomic
from shared.schema import Design, nominal_design

from .cells import CELL_LOG, CellLog
from .config import (
    ROLE_OF_OBJECTIVE,
    STUDIES_DIR,
    CampaignConfig,
    StudySpec,
    crosseval_seeds,
    prepare,
    seeded_terrains,
)
from .crosseval import METRIC_OF_OBJECTIVE, NOMINAL, CrossMatrix, build_matrix, plan_cells, run_cells
from .result import STATE_FINISHED, STATE_NEW, STATE_PARTIAL, CampaignResult, StudyOutcome, command_line
from .sessions import log_session, session_totals
from .tables import PaperRow, write_matrix_csvs, write_paper_csv

logger = logging.getLogger(__name__)


def study_state(spec: StudySpec, folder: Path) -> tuple[str, StudyOutcome | None]:
    """``new`` (nothing there), ``finished`` (every slot logged and the outputs written for exactly
    these settings; its outcome, read from the folder, comes with it) or ``partial`` (anything
    else: ``run_study`` resumes it)."""
    config = spec.config
    if not (folder / RUN_FILE).exists() and not (folder / LOG_FILE).exists():
        return STATE_NEW, None
    try:
        summary = json_limits.loads((folder / "summary.json").read_text())
        nominal = json_limits.loads((folder / "nominal.json").read_text())
    except (OSError, ValueError):
        return STATE_PARTIAL, None
    if not isinstance(summary, dict) or summary.get("config") != json_safe(config.to_dict()):
        return STATE_PARTIAL, None
    records = read_log(folder / LOG_FILE).records
    if not {r.index for r in records} >= set(range(config.trials)) or summary.get("trials") != len(records):
        return STATE_PARTIAL, None
    if not isinstance(nominal, dict) or nominal.get("settings") != nominal_settings(config):
        return STATE_PARTIAL, None
    return STATE_FINISHED, StudyOutcome(spec, folder, records, best_record(records, config.objective_spec),
                                        nominal.get("metrics"), STATE_FINISHED, 0, summary.get("wall_s_this_session"))


def run_campaign(config: CampaignConfig, out_dir: str | Path, *, resume: bool = False, workers: int | None = None,
                 scheduler: str | None = None, executor_kind: str | None = None, show_progress: bool = True,
                 stream: IO[str] | None = None, export: bool = True,
                 proposer_options: Mapping[str, Any] | None = None) -> CampaignResult:
    """Run (or resume) the campaign in ``out_dir`` and write its outputs; progress is logged (INFO),
    and ``stream``, if given, takes the studies' progress lines or bars instead of the log."""
    out = Path(out_dir)
    evaluator = load_evaluator(config.evaluator)
    specs = config.studies()
    for spec in specs[:len(config.terrains)]:
        check_terrain(spec.config)
    seeded = seeded_terrains(config.evaluator, config.terrains)
    if scheduler and not executor_kind:
        with open_executor(workers, scheduler):
            pass  # an unreachable scheduler is said before any folder is made
    prepare(out, config, resume)
    start_unix, start = time.time(), time.perf_counter()
    log_session(out, {"event": "start", "unix": start_unix, "resume": bool(resume), "trials": config.trials})

    outcomes: list[StudyOutcome] = []
    for number, spec in enumerate(specs, start=1):
        folder = out / STUDIES_DIR / spec.name
        state, finished = study_state(spec, folder)
        if show_progress:
            what = {STATE_NEW: "starting", STATE_PARTIAL: "resuming", STATE_FINISHED: "finished earlier, kept"}[state]
            logger.info("[%d/%d] %s on %s: %s (%s)", number, len(specs), spec.objective, spec.terrain, what, folder)
        if finished is not None:
            outcomes.append(finished)
            continue
        result = run_study(spec.config, folder, resume=state == STATE_PARTIAL, workers=workers, scheduler=scheduler,
                           executor_kind=executor_kind, show_progress=show_progress, stream=stream, export=False,
                           proposer_options=proposer_options)
        outcomes.append(StudyOutcome(spec, folder, result.records, result.best, result.nominal_metrics, state,
                                     result.engine.new_trials if result.engine else 0,
                                     result.engine.wall_s if result.engine else None))

    compared = config.crosseval_objective
    by_name = {o.spec.design_name: o for o in outcomes}
    designs: dict[str, Design] = {}
    for o in outcomes:
        if o.best is not None:
            designs[o.spec.design_name] = design_of(o.best, o.spec.config, "best design")
    cross = {o.spec.design_name: designs[o.spec.design_name] for o in outcomes
             if o.spec.objective == compared and o.spec.design_name in designs}
    cross[NOMINAL] = nominal_design()
    own = {o.spec.terrain: o.spec.design_name for o in outcomes
           if o.spec.objective == compared and o.spec.design_name in cross}
    seeds = {t: crosseval_seeds(config, t, seeded) for t in config.terrains}
    plans = plan_cells(cross, config, seeds)
    with CellLog(out / CELL_LOG) as log:
        if show_progress:
            reused = sum(1 for p in plans if p.key in log.cells)
            logger.info("cross-evaluation: %d designs x %d terrains, %d cells (%d finished earlier)",
                        len(cross), len(config.terrains), len(plans), reused)
        new_cells = 0
        if any(p.key not in log.cells for p in plans):
            with open_executor(workers, scheduler, kind=executor_kind) as handle:
                new_cells = run_cells(plans, evaluator, config, handle, log, quiet=not show_progress)
        matrix = build_matrix(list(cross), own, config, seeds, plans, log, METRIC_OF_OBJECTIVE[compared])

    rows = tuple(paper_rows(config, outcomes))
    design_paths = write_designs(out, designs, matrix, by_name, export)
    wall_s = time.perf_counter() - start
    log_session(out, {"event": "end", "unix": time.time(), "start_unix": start_unix, "wall_s": wall_s,
                      "new_trials": sum(o.new_trials for o in outcomes), "new_cells": new_cells})
    result = CampaignResult(out, config, tuple(outcomes), rows, matrix, design_paths, {}, new_cells, wall_s)
    result.outputs.update(write_outputs(result, seeds))
    return result


def paper_rows(config: CampaignConfig, outcomes: Sequence[StudyOutcome]) -> list[PaperRow]:
    """Per terrain: the EOP's and SOP's best trials and the nominal (from the EOP's study, else the SOP's)."""
    rows = []
    for terrain in config.terrains:
        of = {o.spec.objective: o for o in outcomes if o.spec.terrain == terrain}
        eop, sop = of.get("efficiency"), of.get("speed")
        nominal = next((o.nominal for o in (eop, sop) if o is not None and o.nominal is not None), None)
        rows.append(PaperRow(
            terrain,
            eop.best.metrics if eop is not None and eop.best is not None else None,
            sop.best.metrics if sop is not None and sop.best is not None else None,
            nominal,
            eop.best.index if eop is not None and eop.best is not None else None,
            sop.best.index if sop is not None and sop.best is not None else None))
    return rows


def write_designs(out: Path, designs: Mapping[str, Design], matrix: CrossMatrix,
                  by_name: Mapping[str, StudyOutcome], export: bool) -> dict[str, Path]:
    """``designs/NAME.json`` (pushable; meta says terrain, objective, metrics, cross-evaluation) and
    ``whegs/NAME/`` for every study's best design."""
    folder = out / "designs"
    folder.mkdir(exist_ok=True)
    paths: dict[str, Path] = {}
    for name, design in designs.items():
        o = by_name[name]
        role = ROLE_OF_OBJECTIVE[o.spec.objective].upper()
        meta: dict[str, Any] = {
            "name": f"{role} {o.spec.terrain}: best {o.spec.objective} on {o.spec.terrain}",
            "source": "rhex-codesign campaign", "role": role, "study": f"{STUDIES_DIR}/{o.spec.name}",
            "nominal_metrics": json_safe(o.nominal)}
        if name in matrix.designs:
            meta["crosseval"] = {t: {"seeds": list(matrix.cells[(name, t)].seeds),
                                     **{k: v for k, v in matrix.cells[(name, t)].mean.items()},
                                     "ratio_to_nominal": matrix.ratio(name, t)}
                                 for t in matrix.terrains}
        path = folder / f"{name}.json"
        atomic_write(path, (design.with_meta(**json_safe(meta)).to_json() + "\n").encode())
        paths[name] = path
        if export:
            from offboard.export.whegs import export_whegs

            export_whegs(design, out / "whegs" / name)
    return paths


def write_outputs(result: CampaignResult, seeds: Mapping[str, Sequence[int]]) -> dict[str, Path]:
    from .heatmap import plot_heatmap
    from .summary import write_summary_md

    out = result.out_dir
    outputs: dict[str, Path] = {}
    outputs["summary_csv"] = write_paper_csv(out / "summary.csv", result.rows)
    outputs["crosseval_csv"], outputs["crosseval_matrix"] = write_matrix_csvs(
        out / "crosseval.csv", out / "crosseval_matrix.csv", result.matrix)
    outputs["heatmap"] = plot_heatmap(out / "crosseval.png", result.matrix)
    totals = session_totals(out)
    outputs["summary_md"] = write_summary_md(out / "summary.md", result, seeds, totals)
    machine = {
        "config": result.config.to_dict(),
        "command": command_line(result.config),
        "paper_table": [r.csv_row() for r in result.rows],
        "crosseval": {"metric": result.matrix.metric, "designs": list(result.matrix.designs),
                      "terrains": list(result.matrix.terrains), "own": dict(result.matrix.own),
                      "seeds": {t: list(s) for t, s in seeds.items()},
                      "mean": {d: {t: result.matrix.value(d, t) for t in result.matrix.terrains}
                               for d in result.matrix.designs},
                      "best": {t: list(result.matrix.best(t)) for t in result.matrix.terrains},
                      "specialised": result.matrix.specialised()},
        "designs": {k: str(v.relative_to(out)) for k, v in result.designs.items()},
        "studies": {s.spec.name: {"trials": len(s.records), "failed": sum(1 for r in s.records if not r.ok),
                                  "fell": sum(1 for r in s.records if r.fell),
                                  "best_trial": s.best.index if s.best else None,
                                  "state_found": s.state, "new_trials": s.new_trials, "wall_s": s.wall_s,
                                  "trial_cpu_s": sum(r.cpu_s for r in s.records)}
                    for s in result.studies},
        "wall_s_sessions": totals.wall_s,
        "sessions": totals.started,
        "sessions_interrupted": totals.interrupted,
        "missing_designs": result.missing,
    }
    write_json_atomic(out / "campaign_summary.json", json_safe(machine))
    outputs["campaign_summary"] = out / "campaign_summary.json"
    return outputs

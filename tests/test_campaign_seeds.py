"""``campaign --seeds N``: N optimiser seeds per study, every figure as median and min-max over them,
each seed's robust picks cross-evaluated; on the terrain-dependent synthetic evaluator."""

from __future__ import annotations

import csv
import json
import statistics

import pytest

from offboard.campaign.cells import read_cells
from offboard.campaign.config import CampaignConfig
from offboard.campaign.runner import run_campaign
from offboard.cli import main
from offboard.opt.runlog import read_log
from shared.schema import load_design

SYNTHETIC = "offboard.campaign.synthetic:terrain_trial"
TERRAINS = ("flat", "rough")
SEEDS = (2, 3)


CONFIG = CampaignConfig(terrains=TERRAINS, trials=6, seed=2, seeds=2, method="random", evaluator=SYNTHETIC,
                        robust_top_k=2, robust_copies=3)


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    out = tmp_path_factory.mktemp("seeds") / "c"
    result = run_campaign(CONFIG, out, workers=1, executor_kind="inline", show_progress=False, export=False)
    assert not result.missing
    return out


def _pick(study):
    records = {r.index: r for r in read_log(study / "trials.jsonl").records}
    robust = json.loads((study / "robust.json").read_text())
    return records[robust["pick_trial"]], robust["candidates"][0]


def test_every_study_runs_once_per_seed_in_its_own_folder(finished):
    for objective in ("efficiency", "speed"):
        for terrain in TERRAINS:
            for seed in SEEDS:
                study = finished / "studies" / f"{objective}-{terrain}" / f"seed-{seed}"
                run = json.loads((study / "run.json").read_text())
                assert run["seed"] == seed and run["robust_top_k"] == 2 and run["robust_copies"] == 3
                assert len(read_log(study / "trials.jsonl").records) == 6


def test_each_figure_is_the_median_and_range_over_seeds_of_the_robust_picks(finished):
    machine = json.loads((finished / "campaign_summary.json").read_text())
    for terrain in TERRAINS:
        picks = [_pick(finished / "studies" / f"efficiency-{terrain}" / f"seed-{s}") for s in SEEDS]
        nominals = [json.loads((finished / "studies" / f"efficiency-{terrain}" / f"seed-{s}" / "nominal.json")
                               .read_text())["metrics"]["efficiency_m_per_j"] for s in SEEDS]
        figures = machine["seeds"]["figures"][terrain]
        observed = [r.metrics["efficiency_m_per_j"] for r, _ in picks]
        assert figures["eop_efficiency_m_per_j"]["median"] == pytest.approx(statistics.median(observed))
        assert figures["eop_efficiency_m_per_j"]["low"] == min(observed)
        assert figures["eop_efficiency_m_per_j"]["high"] == max(observed)
        means = [c["mean"] for _, c in picks]
        assert figures["eop_robust_mean_m_per_j"]["median"] == pytest.approx(statistics.median(means))
        ratios = [o / n for o, n in zip(observed, nominals)]
        assert figures["eop_over_nominal_efficiency"]["median"] == pytest.approx(statistics.median(ratios))
    with open(finished / "summary_seeds.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [(int(r["seed"]), r["terrain"]) for r in rows] == [(s, t) for s in SEEDS for t in TERRAINS]
    summary = (finished / "summary.md").read_text()
    assert "## Over optimiser seeds" in summary and "Median over optimiser seeds 2, 3" in summary
    assert "--seeds 2 --robust-top 2 --robust-copies 3" in summary


def test_the_cross_evaluation_runs_each_seeds_robust_pick(finished):
    cells, _, _ = read_cells(finished / "crosseval.jsonl")
    evaluated = {json.dumps(c.design["morphology"], sort_keys=True) + json.dumps(c.design["gait"], sort_keys=True)
                 for c in cells}
    for terrain in TERRAINS:
        for seed in SEEDS:
            pick, _ = _pick(finished / "studies" / f"efficiency-{terrain}" / f"seed-{seed}")
            key = json.dumps(pick.design["morphology"], sort_keys=True) + json.dumps(pick.design["gait"],
                                                                                     sort_keys=True)
            assert key in evaluated
            per_seed = load_design(finished / "designs" / f"eop-{terrain}-seed{seed}.json", require_morphology=True)
            assert per_seed.meta["optimiser_seed"] == seed and set(per_seed.meta["crosseval"]) == set(TERRAINS)
        # The unsuffixed design is the seed whose pick has the best robust mean.
        best_seed = max(SEEDS, key=lambda s: _pick(finished / "studies" / f"efficiency-{terrain}" / f"seed-{s}")[1]
                        ["mean"])
        chosen = load_design(finished / "designs" / f"eop-{terrain}.json", require_morphology=True)
        assert chosen.meta["optimiser_seed"] == best_seed


def test_a_resume_reruns_nothing_and_the_cli_refuses_to_drop_seeds(finished, capsys):
    result = run_campaign(CONFIG, finished, resume=True, workers=1, executor_kind="inline", show_progress=False,
                          export=False)
    assert result.new_cells == 0 and all(s.state == "finished" for s in result.studies)
    assert main(["campaign", "--quiet", "--resume", str(finished), "--seeds", "1"]) == 2
    assert "seeds cannot be dropped" in capsys.readouterr().err


def test_seeds_must_be_a_positive_whole_number():
    with pytest.raises(Exception, match="seeds must be a whole number"):
        CampaignConfig(seeds=0)

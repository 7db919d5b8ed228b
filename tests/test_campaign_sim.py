"""A tiny campaign on the MuJoCo simulator through the CLI: the wiring from the campaign to
``offboard.sim.trial.evaluate`` in worker processes, checked against the studies' own logs."""

from __future__ import annotations

import csv
import json

from offboard.campaign.cells import cell_key, read_cells
from offboard.cli import main
from offboard.opt.runlog import read_log
from offboard.opt.study import DEFAULT_EVALUATOR
from shared.schema import load_design


def _csv(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_tiny_campaign_on_the_simulator_reproduces_its_studies_in_the_cross_evaluation(tmp_path, capsys):
    out = tmp_path / "c"
    assert main(["campaign", "--quiet", "--method", "random", "--trials", "3", "--terrains", "flat", "rough",
                 "--objectives", "efficiency", "--duration", "2", "--cross-seeds", "2", "--workers", "2",
                 "--out", str(out)]) == 0
    assert "cross-evaluation on rough" in capsys.readouterr().out
    rows = {r["terrain"]: r for r in _csv(out / "summary.csv")}
    cells, _, _ = read_cells(out / "crosseval.jsonl")
    for terrain in ("flat", "rough"):
        study = out / "studies" / f"efficiency-{terrain}"
        records = read_log(study / "trials.jsonl").records
        assert sorted(r.index for r in records) == [0, 1, 2] and all(r.ok for r in records)
        best = max(records, key=lambda r: (r.objective[0], -r.index))
        assert float(rows[terrain]["eop_efficiency_m_per_j"]) == best.metrics["efficiency_m_per_j"]
        nominal = json.loads((study / "nominal.json").read_text())["metrics"]
        assert float(rows[terrain]["nominal_speed_mps"]) == nominal["speed_mps"]
        assert nominal["terrain"] == terrain and "cost_of_transport" in nominal   # the simulator's metrics
        # The simulator is deterministic: the EOP on its own terrain and seed, rerun as a cell in another
        # worker process, gives the study's numbers exactly.
        # (Cells are found by the design's parameters: two studies may well find the same design.)
        design = load_design(out / "designs" / f"eop-{terrain}.json", require_morphology=True)
        key = cell_key(design, terrain, 0, 2.0, "electrical", DEFAULT_EVALUATOR)
        own = [c for c in cells if c.key == key]
        assert len(own) == 1 and own[0].metrics["efficiency_m_per_j"] == best.metrics["efficiency_m_per_j"]
        assert design.meta["terrain"] == terrain and design.meta["duration_s"] == 2.0
        assert main(["validate", str(out / "designs" / f"eop-{terrain}.json")]) == 0
        assert len(list((out / "whegs" / f"eop-{terrain}").glob("*.stl"))) == 6
    matrix = {(r["design"], r["terrain"]): r for r in _csv(out / "crosseval.csv")}
    assert matrix[("nominal", "rough")]["seeds"] == "0 1" and matrix[("nominal", "flat")]["seeds"] == "0"
    rough = [c.metrics["distance_m"] for c in cells if c.design_name == "nominal" and c.terrain == "rough"]
    assert len(rough) == 2 and rough[0] != rough[1]          # the seeded ground differs
    assert (out / "crosseval.png").stat().st_size > 10_000

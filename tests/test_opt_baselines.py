"""The baselines: Sobol random search and CMA-ES, with the same constraint, seeds and resume."""

from __future__ import annotations

from offboard.opt import space
from offboard.opt.engine import run_trials
from offboard.opt.executors import ExecutorHandle
from offboard.opt.methods import make_proposer
from offboard.opt.objectives import get_objective
from offboard.opt.runlog import RunLog, read_log
from offboard.opt.synthetic import flaky_trial, hartmann_trial


def run(path, method, evaluator, budget, seed=0, objective="efficiency"):
    obj = get_objective(objective)
    with RunLog(path) as log:
        proposer = make_proposer(method, obj, seed, budget, history=log.records)
        with ExecutorHandle("inline") as handle:
            run_trials(proposer=proposer, evaluator=evaluator, trial_kwargs={"terrain": "flat", "seed": seed},
                       budget=budget, handle=handle, log=log, objective=obj)
        return sorted(log.records, key=lambda r: r.index)


def test_random_search_evaluates_the_feasible_sobol_points_in_slot_order(tmp_path):
    records = run(tmp_path / "t.jsonl", "random", hartmann_trial, 12, seed=7)
    sobol = space.FeasibleSobol(7)
    assert [r.x for r in records] == [sobol.point(i) for i in range(12)]
    assert all(r.proposal["kind"] == "sobol" for r in records)


def test_cmaes_is_reproducible_feasible_and_improves_over_generations(tmp_path):
    # On the smooth speed bowl (one peak), the mean of a generation should rise.
    a = run(tmp_path / "a.jsonl", "cmaes", hartmann_trial, 45, seed=3, objective="speed")
    b = run(tmp_path / "b.jsonl", "cmaes", hartmann_trial, 45, seed=3, objective="speed")
    c = run(tmp_path / "c.jsonl", "cmaes", hartmann_trial, 45, seed=4, objective="speed")
    assert [r.x for r in a] == [r.x for r in b]
    assert [r.x for r in a] != [r.x for r in c]
    assert all(space.is_feasible(r.x) for r in a)
    by_gen = {}
    for r in a:
        by_gen.setdefault(r.proposal["generation"], []).append(r.objective[0])
    assert len(by_gen) == 5 and all(len(v) == 9 for v in by_gen.values())
    assert sum(by_gen[4]) / 9 > sum(by_gen[0]) / 9


def test_cmaes_resumed_from_a_cut_log_replays_to_the_same_trials(tmp_path):
    full = run(tmp_path / "full.jsonl", "cmaes", hartmann_trial, 30, seed=1)
    cut = tmp_path / "cut.jsonl"
    # A run killed in generation 1: 13 finished trials, the others of that generation lost in flight.
    lines = (tmp_path / "full.jsonl").read_text().splitlines(keepends=True)
    cut.write_text("".join(lines[:13]))
    resumed = run(cut, "cmaes", hartmann_trial, 30, seed=1)
    assert [r.x for r in resumed] == [r.x for r in full]
    assert len(read_log(cut).records) == 30


def test_random_search_resumed_fills_the_lost_slots_with_their_own_points(tmp_path):
    full = run(tmp_path / "full.jsonl", "random", hartmann_trial, 8)
    cut = tmp_path / "cut.jsonl"
    lines = (tmp_path / "full.jsonl").read_text().splitlines(keepends=True)
    cut.write_text("".join(line for line in lines if '"index":2,' not in line and '"index":5,' not in line))
    resumed = run(cut, "random", hartmann_trial, 8)
    assert [r.x for r in resumed] == [r.x for r in full]


def test_cmaes_ranks_failed_members_last_and_keeps_going(tmp_path):
    records = run(tmp_path / "t.jsonl", "cmaes", flaky_trial, 27, seed=5)
    assert len(records) == 27
    assert {r.proposal["generation"] for r in records} == {0, 1, 2}
    failed = [r for r in records if not r.ok]
    assert failed and all(r.error for r in failed)
    assert all(r.objective is not None for r in records if r.ok)

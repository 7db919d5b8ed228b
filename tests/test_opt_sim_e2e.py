"""The real thing, tiny: BO on the MuJoCo simulator through the CLI, killed and resumed."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

trial = pytest.importorskip("offboard.sim.trial")
mujoco = pytest.importorskip("mujoco")

from offboard.cli import main  # noqa: E402
from offboard.opt.runlog import read_log  # noqa: E402
from shared.schema import load_design  # noqa: E402


def test_tiny_bo_run_on_the_simulator_survives_sigkill_and_writes_every_output(tmp_path, capsys):
    out = tmp_path / "run"
    log = out / "trials.jsonl"
    args = ["optimize", "--terrain", "flat", "--objective", "efficiency", "--trials", "7", "--seed", "0",
            "--duration", "1", "--workers", "1", "--out", str(out)]
    proc = subprocess.Popen([sys.executable, "-m", "offboard.cli", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while not (log.exists() and log.read_bytes().count(b"\n") >= 3):
            assert proc.poll() is None, proc.stderr.read()
            assert time.monotonic() < deadline, "no 3 trials in 120 s"
            time.sleep(0.05)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    kept = read_log(log).records
    assert 3 <= len(kept) < 7

    assert main([*args[:1], "--quiet", "--resume", str(out)]) == 0
    records = read_log(log).records
    assert sorted(r.index for r in records) == list(range(7))
    assert records[:len(kept)] == kept
    assert any(r.proposal["kind"] == "model" for r in records)
    for r in records:
        assert r.ok, r.error
        assert r.terrain == "flat" and r.seed == 0 and r.worker and r.wall_s > 0
        assert {"distance_m", "speed_mps", "mean_power_w", "energy_j", "efficiency_m_per_j", "fell"} <= set(r.metrics)

    best = load_design(out / "best.json", require_morphology=True)
    assert best.meta["terrain"] == "flat" and best.meta["method"] == "bo"
    # best.json is the robust pick: one of the 3 best trials observed, with its mean over 4 jittered copies.
    top = sorted((r.objective[0] for r in records), reverse=True)[:3]
    assert best.meta["predicted"]["efficiency_m_per_j"] in top
    assert best.meta["robust"]["copies"] == 4 and best.meta["robust"]["min"] <= best.meta["robust"]["mean"]
    model = mujoco.MjModel.from_xml_path(str(out / "scene" / "scene.xml"))
    assert model.nbody > 6
    assert len(list((out / "whegs").glob("wheg_*.stl"))) == 6 and (out / "whegs" / "whegs_plate.3mf").exists()
    report = (out / "report.md").read_text()
    assert "| efficiency_m_per_j |" in report and "![convergence](convergence.png)" in report
    assert (out / "convergence.png").stat().st_size > 1000
    assert f"outputs in {out}/" in capsys.readouterr().out

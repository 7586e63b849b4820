"""Every script in ``benchmarks/`` runs at toy sizes and prints its JSON line, so none can break
unnoticed.

Each script runs in this process as ``__main__`` (``runpy``), with ``--tiny`` (or, for
``time_to_quality.py``, on a two-episode MADAC run written here), and its last line of output
must be one JSON object. The scripts' compiled settings are left out (``--tiny``
implies ``--no-compile``: compiling takes minutes); ``tests/test_fast_update.py`` checks that
they agree with the eager update. ``dataset_io.py --tiny`` skips its peak-memory subprocesses.
"""

from __future__ import annotations

import json
import runpy
import sys
from pathlib import Path

import pytest
import torch

from tests.helpers import short_expert_file

BENCH = Path(__file__).resolve().parent.parent / "benchmarks"


def _run(script: str, argv: list[str], monkeypatch, capsys) -> dict:
    """Run ``benchmarks/<script>`` with ``argv``; returns its last line, parsed as JSON."""
    threads = torch.get_num_threads()
    monkeypatch.setattr(sys, "argv", [str(BENCH / script), *argv])
    monkeypatch.setattr(sys, "path", list(sys.path))  # the scripts may put benchmarks/ on it
    try:
        try:
            runpy.run_path(str(BENCH / script), run_name="__main__")
        except SystemExit as stop:
            assert stop.code in (0, None), f"{script} exited with {stop.code}"
    finally:
        torch.set_num_threads(threads)
    lines = [ln for ln in capsys.readouterr().out.splitlines() if ln.strip()]
    assert lines, f"{script} printed nothing"
    out = json.loads(lines[-1])
    assert isinstance(out, dict) and out, f"{script}: last line no JSON object: {lines[-1]!r}"
    return out


def test_every_benchmark_is_smoke_tested():
    tested = {
        "train_throughput.py",
        "env_throughput.py",
        "maigdt_throughput.py",
        "dataset_io.py",
        "time_to_quality.py",
        "gym_vector_throughput.py",
    }
    assert {p.name for p in BENCH.glob("*.py")} == tested


def test_train_throughput(monkeypatch, capsys):
    out = _run(
        "train_throughput.py", ["--tiny", "--threads", "1", "--profile"], monkeypatch, capsys
    )
    for key in (
        "madac_eager_over_plain",
        "sac_step_over_plain",
        "disc_step_over_plain",
        "deactivate_vmap_bought",
        "group_optimizers_bought",
        "iteration_over_plain",
        "collect_frames_per_s_envs2",
        "maigdt_sequences_per_s",
        "profile_madac_aten_ms",
    ):
        assert out[key] > 0, key
    assert out["group_optimizers_parity_max_rel_loss_diff"] == 0.0  # the same arithmetic


@pytest.mark.parametrize("script", ["env_throughput.py", "maigdt_throughput.py", "dataset_io.py"])
def test_benchmark_prints_its_json_line(script, monkeypatch, capsys):
    out = _run(script, ["--tiny"], monkeypatch, capsys)
    assert all(isinstance(v, (int, float)) for v in out.values())


def test_gym_vector_throughput(monkeypatch, capsys):
    out = _run("gym_vector_throughput.py", ["--tiny"], monkeypatch, capsys)
    assert [r["num_envs"] for r in out["results"]] == [2, 4]
    assert all(
        r["native_env_steps_per_s"] > 0 and r["sync_env_steps_per_s"] > 0 for r in out["results"]
    )


def test_time_to_quality(tmp_path, monkeypatch, capsys):
    import fisher_rl
    from fisher_rl.algos.madac import MADACConfig
    from fisher_rl.data import read_dataset
    from fisher_rl.train import ExperimentConfig, fit

    scen, experts, _, _ = short_expert_file(tmp_path, max_steps=30)
    run = tmp_path / "run"
    (run / ".hydra").mkdir(parents=True)
    (run / ".hydra" / "config.yaml").write_text("{}\n")  # the run's start, as Hydra writes it
    experiment = ExperimentConfig(
        batch_size=8,
        warmup_steps=30,
        frames_per_batch=30,
        utd=0.1,
        episodes=2,
        checkpoint_interval=1,
        progress=False,
        logger="none",
    )
    env = fisher_rl.make_env(str(scen), num_envs=1, seed=0)
    fit(
        MADACConfig(hidden=8, disc_hidden=8),
        experiment,
        env,
        experts=read_dataset(experts),
        out_dir=run,
    )
    assert sorted(p.name for p in (run / "snapshots").glob("episode*.pt"))
    out = _run(
        "time_to_quality.py",
        [
            str(run),
            "--scenario",
            str(scen),
            "--episodes",
            "1",
            "--expert-file",
            str(experts),
            "--threshold=-1e9",
        ],
        monkeypatch,
        capsys,
    )
    assert out["reached"] == 1 and out["of"] == 1 and out["mean_wall_s"] >= 0

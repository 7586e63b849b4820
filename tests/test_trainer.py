"""The one trainer: every learner resumes exactly (killed mid-episode with several envs), and a new
learner needs only its update and a config."""

from __future__ import annotations

import pytest
import torch

import fisher_rl
from fisher_rl.algos.bc import BCConfig
from fisher_rl.algos.common import ACTION_KEY, OBS_KEY
from fisher_rl.algos.cql import CQLConfig, offline_transitions
from fisher_rl.algos.dagger import DAggerConfig
from fisher_rl.algos.gail import GAILConfig
from fisher_rl.algos.madac import MADACConfig
from fisher_rl.algos.maigdt import MAIGDTConfig, observation_stats
from fisher_rl.algos.masac import MASACConfig
from fisher_rl.algos.registry import read_checkpoint
from fisher_rl.algos.waypoint_sac import WaypointSACConfig
from fisher_rl.data import load_sequences, load_transitions, read_dataset
from fisher_rl.envs.waypoint import WaypointConfig, WaypointEnv
from fisher_rl.eval.validation import Validation
from fisher_rl.experts.demos import ExpertPolicy
from fisher_rl.stages.waypoint import TrackingValidation
from fisher_rl.train import ExperimentConfig, fit
from fisher_rl.train.loggers import rewind_logger
from fisher_rl.train.trainer import evaluations_since_best

from .helpers import ideal_tracker, short_expert_file

torch.set_num_threads(1)


class _Killer:
    """A logger that raises once a step counter reaches ``at``: the process killed mid-run."""

    def __init__(self, at):
        self.at = at

    def log_scalar(self, name, value, step=None):
        if step is not None and step >= self.at:
            raise KeyboardInterrupt("killed")


@pytest.fixture(scope="module")
def short(tmp_path_factory):
    d = tmp_path_factory.mktemp("trainer")
    scen, path, td, _ = short_expert_file(
        d, meta={"scenario": {"name": "short"}, "n_agents": 2}, foxglove_every=0
    )
    return scen, path, td


#: a short off-policy experiment: batches of 7 steps per env, checkpoints mid-episode
SAC_RUN = dict(
    batch_size=16,
    warmup_steps=42,
    frames_per_batch=14,
    utd=0.25,
    progress=False,
    logger="none",
    episodes=6,
    checkpoint_interval=1,
    eval_interval=2,
)


def _online(kind, scen, experts):
    """A training call with 2 envs of 60-step episodes, batches of 7 steps per env: the checkpoints
    fall mid-episode."""

    def env(seed=0):
        return fisher_rl.make_env(str(scen), num_envs=2, seed=seed, start_jitter=0.5)

    def run(out, logger=None, resume=None):
        kw = dict(
            seed=3, out_dir=out, validation=Validation.of_env(env(9)), logger=logger, resume=resume
        )
        if kind in ("madac", "maidac"):
            cfg = MADACConfig(
                hidden=16,
                disc_hidden=16,
                discriminator="centralized" if kind == "madac" else "decentralized",
            )
            return fit(cfg, ExperimentConfig(**SAC_RUN), env(), experts=experts, **kw)
        if kind == "masac":
            return fit(MASACConfig(hidden=16), ExperimentConfig(**SAC_RUN), env(), **kw)
        if kind == "dagger":
            base = env()
            expert = ExpertPolicy.for_env(base, tracker=ideal_tracker)
            return fit(
                DAggerConfig(hidden=16, bc_pretrain_updates=5),
                ExperimentConfig(**{**SAC_RUN, "warmup_steps": 0}),
                base,
                experts=experts,
                expert=expert,
                **kw,
            )
        cfg = GAILConfig(
            hidden=16,
            disc_hidden=16,
            num_minibatches=2,
            ppo_epochs=2,
            disc_batch_size=7,
            disc_warmup_iterations=1,
        )
        ex = ExperimentConfig(
            frames_per_batch=14,
            progress=False,
            logger="none",
            episodes=6,
            checkpoint_interval=1,
            eval_interval=2,
        )
        return fit(cfg, ex, env(), experts=experts, **kw)

    return run


def _waypoint():
    """The point-reaching SAC on 2 envs of 70-step episodes, batches of 8 steps per env."""
    task = WaypointConfig(max_steps=70)

    def run(out, logger=None, resume=None):
        cfg = WaypointSACConfig(hidden=[16, 16], ema_decay=0.9)
        ex = ExperimentConfig(
            total_frames=320,
            frames_per_batch=16,
            warmup_steps=32,
            utd=0.25,
            batch_size=16,
            buffer_size=1000,
            eval_interval=2,
            checkpoint_interval=1,
            progress=False,
            logger="none",
        )
        return fit(
            cfg,
            ex,
            WaypointEnv(num_envs=2, cfg=task, seed=3),
            seed=3,
            out_dir=out,
            logger=logger,
            resume=resume,
            validation=TrackingValidation(2, task, None, None),
        )

    return run


def _offline(kind, scen, experts):
    env = fisher_rl.make_env(str(scen))

    def run(out, logger=None, resume=None):
        val = Validation.of_env(fisher_rl.make_env(str(scen), num_envs=2, seed=9))
        ex = ExperimentConfig(
            batch_size=16,
            updates=8,
            eval_interval=3,
            checkpoint_interval=2,
            log_interval=1,
            progress=False,
            logger="none",
        )
        kw = dict(seed=3, out_dir=out, logger=logger, resume=resume, validation=val)
        if kind == "bc":
            data = load_transitions(experts.select(OBS_KEY, ACTION_KEY), batch_size=16)
            return fit(BCConfig(hidden=16), ex, env, dataset=data, **kw)
        if kind == "cql":
            rows = offline_transitions(experts, env.reward_cfg, env.scenario.obstacles)
            return fit(
                CQLConfig(hidden=16, depth=1, num_random=2),
                ex,
                env,
                dataset=load_transitions(rows, batch_size=16),
                **kw,
            )
        # maigdt_paper: the settings of method=fisher (one GDT per AUV, the dataset's statistics)
        paper = {"share_params": False, "obs_norm": "dataset"} if kind == "maigdt_paper" else {}
        cfg = MAIGDTConfig(context=4, embed=16, phi_embed=16, z_dim=4, warmup_steps=2, **paper)
        ex = ExperimentConfig(**{**ex.__dict__, "batch_size": 4})
        data = load_sequences(
            experts.select("agents", "episode").exclude(("agents", "reward")),
            cfg.slice_len,
            batch_size=ex.batch_size * cfg.slice_len,
        )
        cond = experts.get(("agents", "observation"))[: 2 * cfg.context]
        stats = (
            observation_stats(data[: len(data)].get(OBS_KEY)) if cfg.obs_norm == "dataset" else None
        )
        return fit(
            cfg,
            ex,
            env,
            dataset=data,
            conditions={"short": cond},
            obs_stats=stats,
            extra={"arch": cfg.arch(2, env.obs_dim)},
            **kw,
        )

    return run


def _state(out):
    ck = read_checkpoint(out / "checkpoint.pt")
    return {k: v for k, v in ck["modules"].items()}, ck["counters"]


def _equal(a, b) -> bool:
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_equal(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return len(a) == len(b) and all(_equal(x, y) for x, y in zip(a, b, strict=True))
    if torch.is_tensor(a):
        return torch.equal(a, b)
    return a == b


LEARNERS = [
    "madac",
    "maidac",
    "masac",
    "gail",
    "dagger",
    "waypoint",
    "bc",
    "cql",
    "maigdt",
    "maigdt_paper",
]


@pytest.mark.parametrize("kind", LEARNERS)
def test_every_learner_resumes_exactly_after_a_kill(tmp_path, short, kind):
    scen, path, td = short
    experts = read_dataset(path)
    online = kind in ("madac", "maidac", "masac", "gail", "dagger", "waypoint")
    run = (
        _waypoint()
        if kind == "waypoint"
        else _online(kind, scen, experts)
        if online
        else _offline(kind, scen, td)
    )
    whole, crash = tmp_path / "whole", tmp_path / "crash"
    whole.mkdir(), crash.mkdir()
    a = run(whole)
    ma = a[1] if isinstance(a, tuple) else a
    with pytest.raises(KeyboardInterrupt):
        run(crash, logger=_Killer(at=250 if online else 6))
    saved = read_checkpoint(crash / "checkpoint.pt")
    if online:  # killed with episodes in flight: the envs' steps differ from the episodes' starts
        assert 0 < saved["counters"]["episodes"] < ma["episodes"]
        steps = saved["source"]["carrier"].get("step_count").flatten().tolist()
        assert any(0 < s < 60 for s in steps), steps
    else:
        assert 0 < saved["counters"]["updates"] < ma["updates"]
    b = run(crash, resume=crash / "checkpoint.pt")
    mb = b[1] if isinstance(b, tuple) else b
    for key in ("frames", "updates", "episodes"):
        assert mb[key] == ma[key], key
    sa, ca = _state(whole)
    sb, cb = _state(crash)
    assert _equal(sa, sb), "parameters and optimiser states differ"
    assert {k: v for k, v in ca.items() if k != "wall_s"} == {
        k: v for k, v in cb.items() if k != "wall_s"
    }
    assert mb["last"] == ma["last"]
    for part in ("episodes", "evaluations", "train"):
        assert mb["history"][part] == ma["history"][part], part
    assert mb["selection"] == ma["selection"]
    # the kept policy is the same file content
    assert _equal(
        read_checkpoint(whole / "policy.pt")["modules"],
        read_checkpoint(crash / "policy.pt")["modules"],
    )


def test_evaluations_since_best_counts_from_the_last_gain_above_min_delta():
    def hist(*scores):
        return {"evaluations": [{"score": x} for x in scores]}

    assert evaluations_since_best(hist()) == 0
    assert evaluations_since_best(hist(0.1, 0.5, 0.4, 0.6, 0.6, 0.2)) == 2
    # gains of 0.05 do not count at min_delta 0.1: the reference stays at 0.5 until 0.65
    assert evaluations_since_best(hist(0.5, 0.55, 0.6, 0.65, 0.7), min_delta=0.1) == 1
    assert evaluations_since_best(hist(0.5, 0.55, 0.6), min_delta=0.1) == 2


@pytest.mark.parametrize("patience", [1, 2])
def test_patience_stops_a_run_once_validation_stops_improving(tmp_path, short, patience):
    scen, path, td = short
    env = fisher_rl.make_env(str(scen))
    val = fisher_rl.make_env(str(scen), num_envs=2, seed=9)
    rows = offline_transitions(td, env.reward_cfg, env.scenario.obstacles)
    # CQL's validation return creeps up by ~0.005 per update here: min_delta 0.01 makes it a plateau
    cfg = CQLConfig(hidden=16, depth=1, num_random=2)
    ex = ExperimentConfig(
        batch_size=16,
        updates=40,
        eval_interval=1,
        patience=patience,
        min_delta=0.01,
        checkpoint_interval=0,
        progress=False,
        logger="none",
    )
    m = fit(
        cfg,
        ex,
        env,
        dataset=load_transitions(rows, batch_size=16),
        validation=Validation.of_env(val),
        seed=0,
        out_dir=tmp_path,
    )[1]
    evs = m["history"]["evaluations"]
    # it ran until `patience` evaluations in a row brought no gain, and not one update further
    assert m["stopped_by"] == "patience" and m["updates"] < ex.updates
    assert m["updates"] == evs[-1]["updates"] == len(evs)
    assert evaluations_since_best(m["history"], 0.01) == patience
    assert evaluations_since_best({"evaluations": evs[:-1]}, 0.01) < patience
    # the kept policy is the best one seen (strict improvement, whatever min_delta)
    assert m["selection"]["score"] == max(r["score"] for r in evs)
    # patience_after: no early stop before that many updates, then the same rule
    late = ExperimentConfig(**{**ex.__dict__, "patience_after": m["updates"] + 5})
    m2 = fit(
        cfg,
        late,
        env,
        dataset=load_transitions(rows, batch_size=16),
        validation=Validation.of_env(val),
        seed=0,
        out_dir=tmp_path / "late",
    )[1]
    assert m2["stopped_by"] == "patience" and m2["updates"] >= late.patience_after
    assert evaluations_since_best(m2["history"], 0.01) >= patience


def test_patience_after_frames_holds_an_online_run_until_that_many_env_frames(tmp_path, short):
    """Online, patience also waits for ``patience_after_frames`` env frames: short episodes of a
    policy that loses the target early must not let an episode count start patience within a few
    full-length episodes' frames."""
    scen, _, _ = short

    def run(out, after_frames):
        ex = ExperimentConfig(
            **{**SAC_RUN, "episodes": 40, "checkpoint_interval": 0, "eval_interval": 1},
            patience=1,
            min_delta=1e9,
            patience_after_frames=after_frames,
        )
        env = fisher_rl.make_env(str(scen), num_envs=2, seed=0, start_jitter=0.5)
        val = Validation.of_env(fisher_rl.make_env(str(scen), num_envs=2, seed=9))
        return fit(MASACConfig(hidden=16), ex, env, seed=3, out_dir=out, validation=val)[1]

    # min_delta 1e9: no evaluation after the first is a gain, so patience 1 stops at the second
    first = run(tmp_path / "a", 0)
    evs = first["history"]["evaluations"]
    assert first["stopped_by"] == "patience" and len(evs) == 2
    floor = evs[-1]["frames"] + 300
    late = run(tmp_path / "b", floor)
    evs = late["history"]["evaluations"]
    # it ran on past the floor, and stopped at the first evaluation there
    assert late["stopped_by"] == "patience" and late["frames"] >= floor
    assert evs[-1]["frames"] >= floor > evs[-2]["frames"]


def test_a_resumed_runs_csv_log_equals_an_uninterrupted_ones(tmp_path, short):
    """The killed run logged past its last checkpoint; the resumed run logs those steps again. Its
    CSV files end byte for byte as those of the run that was never killed (no replayed rows)."""
    from torchrl.record.loggers.csv import CSVLogger

    class KilledCSV(CSVLogger):
        def __init__(self, at, **kw):
            super().__init__(**kw)
            self.at, self.past = at, 0

        def log_scalar(self, name, value, step=None):
            if step is not None and step >= self.at:
                self.past += 1
                if self.past > 2:  # two rows logged past the checkpoint at 6, then killed
                    raise KeyboardInterrupt("killed")
            super().log_scalar(name, value, step=step)

    scen, path, td = short
    run = _offline("cql", scen, td)
    whole, crash = tmp_path / "whole", tmp_path / "crash"
    whole.mkdir(), crash.mkdir()
    run(whole, logger=CSVLogger(exp_name="cql", log_dir=str(whole)))
    with pytest.raises(KeyboardInterrupt):
        run(crash, logger=KilledCSV(7, exp_name="cql", log_dir=str(crash)))
    assert read_checkpoint(crash / "checkpoint.pt")["counters"]["updates"] == 6
    files = sorted(p.relative_to(whole) for p in (whole / "cql" / "scalars").rglob("*.csv"))
    # rows past the checkpoint
    assert any((crash / f).read_text().splitlines()[-1].startswith("7,") for f in files)
    run(crash, logger=CSVLogger(exp_name="cql", log_dir=str(crash)), resume=crash / "checkpoint.pt")
    assert files and files == sorted(
        p.relative_to(crash) for p in (crash / "cql" / "scalars").rglob("*.csv")
    )
    for f in files:
        assert (crash / f).read_text() == (whole / f).read_text(), f


def test_rewind_logger_cuts_csv_rows_past_the_step_and_purges_tensorboard(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
    from torchrl.record.loggers.csv import CSVLogger
    from torchrl.record.loggers.tensorboard import TensorboardLogger

    first = CSVLogger(exp_name="x", log_dir=str(tmp_path))
    for step in (1, 5, 6, 9):
        first.log_scalar("eval/score", step / 10, step=step)
    again = CSVLogger(exp_name="x", log_dir=str(tmp_path))
    rewind_logger(again, 5)
    again.log_scalar("eval/score", 0.7, step=7)
    assert (
        tmp_path / "x" / "scalars" / "eval" / "score.csv"
    ).read_text() == "1,0.1\n5,0.5\n7,0.7\n"

    tb = TensorboardLogger(exp_name="tb", log_dir=str(tmp_path))
    for step in (1, 5, 6, 9):
        tb.log_scalar("score", step / 10, step=step)
    tb.experiment.close()
    tb2 = TensorboardLogger(exp_name="tb", log_dir=str(tmp_path))
    rewind_logger(tb2, 5)
    tb2.log_scalar("score", 0.7, step=7)
    tb2.experiment.close()
    acc = EventAccumulator(str(tmp_path / "tb"))
    acc.Reload()
    assert [(e.step, round(e.value, 6)) for e in acc.Scalars("score")] == [
        (1, 0.1),
        (5, 0.5),
        (7, 0.7),
    ]
    rewind_logger(None, 3)  # no logger: nothing to do


def test_validation_curve_keeps_the_danger_time_of_flat_and_per_task_evaluations():
    from fisher_rl.train.trainer import validation_curve

    flat = {
        "frames": 400,
        "episodes": 2,
        "updates": 100,
        "score": 0.5,
        "normalised_return": 0.5,
        "danger_time": 3.0,
        "best": True,
        "min_obstacle_distance": 9.0,
    }
    # two tasks (CQL, MAIGDT): each task's indicators under its name; by hand,
    # the means are 0.3 and 1.0 s
    nested = {
        "frames": 0,
        "updates": 500,
        "score": 0.3,
        "best": False,
        "cw": {"normalised_return": 0.2, "return": -4.0, "danger_time": 0.0},
        "ccw": {"normalised_return": 0.4, "return": -2.0, "danger_time": 2.0},
    }
    first, second = validation_curve({"evaluations": [flat, nested]})
    assert first == {
        "frames": 400,
        "episodes": 2,
        "updates": 100,
        "normalised_return": 0.5,
        "danger_time": 3.0,
        "score": 0.5,
        "best": True,
    }
    assert second == {
        "frames": 0,
        "updates": 500,
        "normalised_return": pytest.approx(0.3),
        "return": -3.0,
        "danger_time": 1.0,
        "score": 0.3,
        "best": False,
    }
    assert validation_curve({}) == []

"""The command line around sweeps: Hydra's flag errors as one line, and sweep directory names."""

from __future__ import annotations

from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from fisher_rl.config import CONF_DIR, register_configs

register_configs()


def test_multirun_with_cfg_is_one_error_line(run_cli):
    code, out, err = run_cli("-m", "seed=0,1", "--cfg", "hydra")
    assert code == 2 and out == ""
    assert err == [
        "error: Only one of --run, --multirun, --cfg, --info and --shell_completion "
        "can be specified"
    ]


def test_the_same_error_shows_its_traceback_in_debug_mode(run_cli):
    code, _, _ = run_cli("-m", "seed=0,1", "--cfg", "hydra", FISHER_RL_DEBUG="1")
    assert isinstance(code, ValueError)


def test_path_overrides_stay_out_of_sweep_directory_names():
    overrides = [
        "paths.data=/data/shared/fisher",
        "path=runs/x/file.mcap",
        "evaluate.registry=results/t2",
        "seed=3",
        "resume=true",
        "reward=split",
    ]
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
        cfg = compose(
            config_name="config", overrides=["stage=evaluate", *overrides], return_hydra_config=True
        )
    assert cfg.hydra.job.override_dirname == "reward=split,seed=3,stage=evaluate"
    assert "override_dirname" in OmegaConf.to_container(cfg.hydra.sweep, resolve=False)["subdir"]

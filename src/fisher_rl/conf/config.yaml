# Root config of `python -m fisher_rl`.  Schema: fisher_rl.config.Config (a typo fails at once).
defaults:
  - base_config
  - dynamics: remus100
  - stage: pipeline
  - _self_

scenario: "1"          # id of conf/scenarios/<id>.yaml, or a path to a scenario YAML
n_agents: 2
num_envs: 8            # training envs collected from at once (chosen on validation returns: docs/results.md)
reward: mixed          # cooperative | mixed | split (eq. 15); env.reward.setting reads ${reward}
seed: 0
device: cpu
n_experts: 10
expert_seed: 0         # seed of the shared expert demonstrations (not the training seed: every job shares them)
discriminator: centralized  # MADAC's and GAIL's: centralized (MADAC) | decentralized (MAIDAC); their stages read ${discriminator}
validation_suite: validation   # conf/suites/<name>.yaml: what training evaluates on (never a test suite)
train_conditions: nominal      # nominal | suite: training envs draw the validation suite's perturbations per episode
env:
  reward:
    setting: ${reward}   # an alias of the root `reward`: set that one

resume: false          # true: continue the latest run with the same overrides

hydra:
  run:
    dir: outputs/${stage}/scenario${scenario}_n${n_agents}/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: multirun/${stage}/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}_${hydra.job.override_dirname}
  job:
    chdir: false
    config:
      override_dirname:
        # keys that hold paths (or resume) stay out of sweep directory names: a path is where
        # things are, not what a job is, and its slashes would nest the directories
        exclude_keys: [resume, paths.data, path, expert.path, madac.expert_path, gail.expert_path,
                       masac.expert_path, bc.expert_path, dataset.checkpoint, dataset.out,
                       evaluate.policy, evaluate.registry, evaluate.gif, pipeline.work_dir,
                       pipeline.registry, report.out, export.minari_dir, export.npz]

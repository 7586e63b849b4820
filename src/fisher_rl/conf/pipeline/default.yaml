# pipeline.*: the pipeline's own settings (schema: fisher_rl.stages.pipeline.PipelineConfig): where
# artefacts are kept, what is evaluated and published, and our optional steps. Its steps' settings
# are their stages' own: madac.*, dataset.rollout.*, maigdt.*, evaluate.*, expert.*.
defaults:
  - schema
  - _self_

work_dir: null        # default: <paths.data>/pipeline (artefacts keyed by config hash)
methods: [experts, madac, maigdt]
# a finished stage=madac run's directory: stage 2 rolls out its kept policy and snapshots instead
# of training MADAC (madac.* is then not read; the run must match this job's scenario, N, reward, seed)
stage1_from: null
maigdt_with_experts: false  # true: MAIGDT also trains on the expert demonstrations (our addition)
# DART rollouts of the expert for MAIGDT (our addition; 0: off): its noise-free actions in the
# states of noisy rollouts. Levels x half action range, AR(1) in time (docs/maigdt.md)
expert_dart:
  episodes: 0
  snapshots: 0
  noise_levels: [0.3, 0.5, 0.7]
  noise_correlation: 0.95
  action_label: clean
  publish: false
# DAgger-style refinement (our addition; episodes 0: off): the trained MAIGDT drives the expert's
# rollouts in noise_burst of every noise_period steps, the expert takes over in between, and MAIGDT
# continues from its checkpoint for refine_updates more updates with these take-overs
takeover:
  episodes: 0
  snapshots: 0
  noise_levels: [0.0]    # on the driver's action
  noise_burst: 50
  noise_period: 100
  publish: false
refine_updates: 1000
refine_sampling: null  # maigdt.algo.sampling in the refinement rounds (null: as round 1)
refine_rounds: 1       # DAgger iterations: round r+1's take-overs are driven by round r's MAIGDT

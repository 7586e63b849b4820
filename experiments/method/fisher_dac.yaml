# @package _global_
# method=fisher_dac (ours): FISHER with method=stage1_dac's stage 1 (the paper's MADAC with DAC's own
# discriminator defaults: no spectral norm, gradient penalty 10, D learning rate 1e-3; trained, as
# every stage-1 candidate of experiments/stage1_recipe.yaml, with MASAC's frame floor) and
# method=fisher's stage 2 exactly (the offline dataset of 40 rollouts of the kept policy and 3
# training snapshots; MAIGDT on it alone). Columns: stage1_dac (stage 1) and fisher_dac.
#   python -m fisher_rl -cd experiments -cn table2 method=fisher_dac seed=0
# On a stage1_dac run that has finished already (its own job directory, e.g. from the recipe sweep),
# stage 2 alone: add pipeline.stage1_from=<that directory> (madac.* below is then not read; the run's
# scenario, N, reward and seed must be this job's).
defaults:
  - fisher
  - _self_

pipeline:
  label: fisher_dac
  stage1_label: stage1_dac
  methods: [madac, madac_safe, maigdt, maigdt_safe]
madac:
  algo:
    use_spectral_norm: false
    gp_weight: 10.0
    lr_discriminator: 1.0e-3
  experiment:
    patience_after_frames: 190000   # MASAC's floor, as method=stage1_dac

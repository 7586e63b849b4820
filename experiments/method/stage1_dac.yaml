# @package _global_
# method=stage1_dac (ours): stage1_paper with DAC's own discriminator defaults (Kostrikov et al. 2019):
# no spectral norm, gradient penalty 10, D learning rate 1e-3; DAC's uniform replay of absorbing rows.
defaults:
  - stage1_paper
  - _self_

madac:
  algo:
    use_spectral_norm: false
    gp_weight: 10.0
    lr_discriminator: 1.0e-3

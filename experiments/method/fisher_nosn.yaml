# @package _global_
# method=fisher_nosn: method=fisher with the discriminator's spectral norm off (the project's MADAC
# default: with it on, D's logits stay within about +-0.2 and the reward barely separates the
# learner from the experts; docs/madac.md). Everything else is the paper's recipe.
defaults:
  - fisher
  - _self_

pipeline:
  label: fisher_nosn
  stage1_label: madac_nosn
madac:
  algo:
    use_spectral_norm: false

# The stage-1 recipe, chosen on validation: scenario 4, N = 2, two training seeds per candidate, each
# trained as MASAC is (patience from 190,000 env frames on). The paper's recipe (stage1_paper) and one
# change of it per candidate (ours): the absorbing fix, DAC's discriminator defaults, BC anchoring,
# training under the suites' conditions; and one combination, BC anchoring with the absorbing fix
# (stage1_bc_absorbing). Every evaluation logs the discriminator's logits (disc_*).
#   python -m fisher_rl -cd experiments -cn stage1_recipe -m                      # 12 jobs, 2 at a time
#   python -m fisher_rl -cd experiments -cn stage1_recipe -m method=stage1_bc seed=0   # one job
#   python experiments/plot_training.py multirun/stage1_recipe/<time> --discriminator --x frames
# Nothing here reads the test suite: the choice is made on the validation scores in metrics.json.
defaults:
  - config
  - method: stage1_paper
  - override hydra/launcher: two_cores
  - _self_

scenario: "4"
n_agents: 2

hydra:
  sweep:
    dir: multirun/stage1_recipe/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}_${hydra.runtime.choices.method}_n${n_agents}_seed${seed}
  sweeper:
    params:
      method: stage1_paper,stage1_absorbing,stage1_dac,stage1_bc,stage1_suite,stage1_bc_absorbing
      seed: 0,1

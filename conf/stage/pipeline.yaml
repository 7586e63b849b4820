# stage=pipeline (the default): experts -> MADAC -> offline dataset -> MAIGDT -> evaluation -> report.
# Budgets are sized for `make run` (<= 15 min on 2 cores, scenario 1); schema:
# fisher_rl.stages.pipeline.PipelineConfig (each step's full stage config is under its name).
defaults:
  - pipeline_schema
  - _self_

name: pipeline
work_dir: null        # default: <paths.data>/pipeline (artefacts keyed by config hash)
methods: [experts, madac, maigdt]
maigdt_with_experts: false  # true: MAIGDT also trains on the expert demonstrations (our addition)

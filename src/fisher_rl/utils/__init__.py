"""Small shared helpers, one module each.

* :mod:`.io`: atomic file writes (a temporary name beside the target, renamed when complete).
* :mod:`.locks`: the inter-process file lock that keeps parallel jobs from building one file twice.
* :mod:`.provenance`: where a file came from (code version, git commit, time).
* :mod:`.rng`: every random stream of a run, saved and restored together.
* :mod:`.threads`: a learner's thread count, set for its work and given back after.
* :mod:`.torch_files`: checkpoints and policy files as tensors and plain data only.
* :mod:`.validation`: one-line argument checks shared by the environments.
"""

"""Pure batched torch physics: no TorchRL, no Hydra.

Every function works on tensors shaped ``[num_envs, n_agents, ...]`` so that the
environment in :mod:`fisher_rl.envs` is a thin wrapper around these kernels.
"""

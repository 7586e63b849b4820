"""What a trained MAIGDT's action predictions rely on: teacher-forced ablations on TED files.

    python experiments/diagnose_maigdt.py <maigdt checkpoint.pt> <dataset.mcap> [<more.mcap> ...]
        [--sequences 512] [--seed 0]

For each file, ``--sequences`` training slices are sampled (as training samples them, without the
steps it does not imitate) and the
policy weights of the checkpoint (the EMA copy when there is one) predict every context step's
action; the mean squared error is reported in normalised action units ([-1, 1] per dimension),
surge and yaw apart, for the inputs as they are and with one input swapped:

* ``z from another slice``: z of a random other slice of the batch (how much z is used);
* ``actions from another slice``: the action tokens of another slice (how much the prediction
  leans on a_<t, the copycat shortcut a_t ~ a_{t-1});
* the references ``copy previous action`` and ``mean action``;
* for a file of stochastic rollouts (``dataset.rollout.sample_policy``, which records each step's
  ``loc``), ``the policy's own mean``: the squared error between the recorded actions and the
  deterministic action ``tanh(loc)`` of the policy that drew them, over the whole file and per
  source checkpoint. It is what a perfect clone of each source policy would score, the floor that
  the sampling noise sets under ``as recorded``.

A model that has learned the task is far below ``mean action`` with its own inputs and gets much
worse with another slice's z; one that copies gets much worse with another slice's actions.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

from fisher_rl.algos.common import ACTION_KEY, OBS_KEY
from fisher_rl.algos.maigdt import model_from_state, sequence_batch
from fisher_rl.algos.maigdt_data import DROP_KEY, drop_flagged_steps, read_offline_datasets
from fisher_rl.algos.registry import read_checkpoint
from fisher_rl.data import load_sequences, read_dataset
from fisher_rl.envs.tracking import make_env


def _row(name: str, err: torch.Tensor) -> str:
    return f"  {name:<34} {err.mean():8.4f} {err[..., 0].mean():8.4f} {err[..., 1].mean():8.4f}"


def diagnose(model, path: str, n_agents: int, obs_dim: int, sequences: int) -> list[str]:
    cfg = model.cfg
    td, _ = read_offline_datasets([path], cfg, n_agents, obs_dim)
    if DROP_KEY in td.keys():
        # as training samples them: without the perturbed steps of a burst file
        td, _ = drop_flagged_steps(td)
    flat = load_sequences(td, cfg.slice_len, batch_size=sequences * cfg.slice_len).sample()
    b = sequence_batch(flat, cfg.slice_len, cfg.context)
    obs, act = b.get(OBS_KEY), b.get(ACTION_KEY)  # [B, L, N, obs], [B, K, N, 2]
    k, off = cfg.context, cfg.phi_offset
    perm = torch.roll(torch.arange(obs.shape[0]), 1)  # another slice for every slice
    target = model.act(act)

    def err(pred):  # [B, K, N, 2] in action units -> squared error in [-1, 1] units
        return (model.act(pred) - target).pow(2)

    with torch.no_grad():
        z = model.z(obs[:, off:].transpose(1, 2))
        s, a = obs[:, :k].transpose(1, 2), act.transpose(1, 2)
        runs = {
            "as recorded": model.predict(z, s, a),
            "z from another slice": model.predict(z[perm], s, a),
            "actions from another slice": model.predict(z, s, a[perm]),
        }
    lines = [
        f"{path}: {obs.shape[0]} slices of {cfg.slice_len} steps; squared error (normalised units)",
        f"  {'inputs':<34} {'all':>8} {'surge':>8} {'yaw':>8}",
    ]
    lines += [_row(name, err(p.transpose(1, 2))) for name, p in runs.items()]
    prev = torch.cat([act[:, :1], act[:, :-1]], 1)
    lines.append(_row("copy previous action", err(prev)))
    lines.append(_row("mean action", err(act.mean((0, 1), keepdim=True).expand_as(act))))
    return lines + _sampling_floor(path, model)


def _sampling_floor(path: str, model) -> list[str]:
    """The ``the policy's own mean`` rows: recorded actions against ``tanh(loc)`` of the policy that
    sampled them (its deterministic action, in the normalised units), whole file and per source."""
    td, meta = read_dataset(path, with_metadata=True)
    if ("agents", "loc") not in td.keys(True):
        return []
    sq = (model.act(td.get(ACTION_KEY)) - torch.tanh(td.get(("agents", "loc")))).pow(2)  # [T, N, 2]
    lines = [_row("the policy's own mean", sq)]
    source = {int(e["episode"]): Path(e["checkpoint"]).name for e in meta.get("episodes", [])}
    episode = td.get("episode")
    for name in sorted(set(source.values())):
        mask = torch.isin(episode, torch.tensor([e for e, n in source.items() if n == name]))
        lines.append(_row(f"  of {name} ({int(mask.sum())} st.)", sq[mask]))
    return lines


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("checkpoint")
    p.add_argument("datasets", nargs="+")
    p.add_argument("--sequences", type=int, default=512)
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args()
    torch.manual_seed(a.seed)
    state = read_checkpoint(a.checkpoint)
    extra, arch = state["extra"], state["extra"]["arch"]
    env = make_env(extra["tasks"][0], num_envs=1, n_agents=arch["n_agents"])  # for its action box
    model = model_from_state(state, env.action_low, env.action_high, path=a.checkpoint).eval()
    for path in a.datasets:
        print("\n".join(diagnose(model, path, arch["n_agents"], arch["obs_dim"], a.sequences)))


if __name__ == "__main__":
    from fisher_rl.__main__ import EXIT_USER_ERROR, USER_ERRORS, _one_line

    try:
        main()
    except USER_ERRORS as err:  # a bad file or checkpoint: one line, as the CLI prints it
        print(f"error: {_one_line(err)}", file=sys.stderr)
        raise SystemExit(EXIT_USER_ERROR) from None

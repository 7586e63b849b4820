"""The closed-loop AUV over one control step: velocity controller + Fossen model.

Kept apart from the environment so that the physics can be tested (and compiled with
``torch.compile``) on its own.
"""

from __future__ import annotations

import torch

from .controller import ControllerGains, velocity_controller
from .dynamics import FossenParams, fossen_step

__all__ = ["advance_vehicles"]


def advance_vehicles(
    eta: torch.Tensor,
    nu: torch.Tensor,
    command: torch.Tensor,
    params: FossenParams,
    gains: ControllerGains,
    dt: float,
    substeps: int = 1,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Hold ``command = [v, omega]`` for ``dt`` seconds, split into ``substeps`` Euler steps.

    Shapes: ``eta``, ``nu`` ``[..., 3]``; ``command`` ``[..., 2]``.  The controller runs at the
    sub-step rate (as a real inner loop runs faster than the 12.5 Hz policy).
    """
    h = dt / substeps
    for _ in range(substeps):
        tau = velocity_controller(nu, command, params, gains)
        eta, nu = fossen_step(eta, nu, tau, params, h)
    return eta, nu

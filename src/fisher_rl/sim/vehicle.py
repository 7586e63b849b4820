"""The closed-loop AUV over one control step: velocity controller + Fossen model.

:class:`VehicleModel` holds the model's coefficients as tensors on the simulation device,
built once, so the hot loop allocates nothing but its results.  The arithmetic is the same
as :func:`~fisher_rl.sim.controller.velocity_controller` followed by
:func:`~fisher_rl.sim.dynamics.fossen_step` (a test checks that), written with fewer,
vectorised tensor ops because at small batch the op count is the cost.
"""

from __future__ import annotations

from typing import NamedTuple

import torch

from .controller import ControllerGains
from .dynamics import FossenParams, wrap_angle

__all__ = ["VehicleModel", "advance_vehicles"]

# Decaying velocities would become float subnormals, which make later sin/cos hundreds of
# times slower on CPUs; anything below this is physically zero.
_TINY = 1e-20


class VehicleModel(NamedTuple):
    inv_mass: torch.Tensor  # [3]
    d_lin: torch.Tensor  # [3]
    d_quad: torch.Tensor  # [3]
    coriolis: torch.Tensor  # [3] (-m22, m11, m22 - m11): C(nu) nu = coef * (v r, u r, u v)
    restoring: torch.Tensor | None  # [3] or None when zero
    gain: torch.Tensor  # [3] (m11 k_u, 0, m33 k_r)
    actuated: torch.Tensor  # [3] (1, 0, 1): surge and yaw only
    force_limit: torch.Tensor | None  # [3] or None
    cmd_map: torch.Tensor  # [2, 3] maps [v, omega] to the velocity set-point [v, 0, omega]

    @classmethod
    def build(cls, p: FossenParams, g: ControllerGains, device=None, dtype=torch.float32) -> VehicleModel:
        t = lambda xs: torch.tensor(xs, dtype=dtype, device=device)  # noqa: E731
        restoring = None if (p.g_x, p.g_y, p.g_psi) == (0.0, 0.0, 0.0) else t([p.g_x, p.g_y, p.g_psi])
        limit = None
        if g.max_surge_force is not None or g.max_yaw_moment is not None:
            inf = float("inf")
            limit = t([g.max_surge_force or inf, inf, g.max_yaw_moment or inf])
        return cls(
            inv_mass=t([1.0 / p.m11, 1.0 / p.m22, 1.0 / p.m33]),
            d_lin=t([p.d_lin_u, p.d_lin_v, p.d_lin_r]),
            d_quad=t([p.d_quad_u, p.d_quad_v, p.d_quad_r]),
            coriolis=t([-p.m22, p.m11, p.m22 - p.m11]),
            restoring=restoring,
            gain=t([p.m11 * g.k_u, 0.0, p.m33 * g.k_r]),
            actuated=t([1.0, 0.0, 1.0]),
            force_limit=limit,
            cmd_map=t([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]),
        )


_PAIR_A = (1, 0, 0)  # v, u, u
_PAIR_B = (2, 2, 1)  # r, r, v


def advance_vehicles(
    eta: torch.Tensor, nu: torch.Tensor, command: torch.Tensor, model: VehicleModel, dt: float,
    substeps: int = 1,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Hold ``command = [v, omega]`` for ``dt`` s, in ``substeps`` Euler steps (eq. 3-4).

    Shapes: ``eta``, ``nu`` ``[..., 3]``, ``command`` ``[..., 2]``.  The inner controller
    (feedback linearisation, see :mod:`~fisher_rl.sim.controller`) runs at the sub-step rate.
    """
    h = dt / substeps
    setpoint = command @ model.cmd_map  # [..., 3] = (v, 0, omega)
    for _ in range(substeps):
        comp = model.coriolis * nu[..., _PAIR_A] * nu[..., _PAIR_B] + (model.d_lin + model.d_quad * nu.abs()) * nu
        if model.restoring is not None:
            comp = comp + model.restoring
        tau = (comp + model.gain * (setpoint - nu)) * model.actuated
        if model.force_limit is not None:
            tau = torch.maximum(torch.minimum(tau, model.force_limit), -model.force_limit)
        psi = eta[..., 2]
        c, s = torch.cos(psi), torch.sin(psi)
        u, v = nu[..., 0], nu[..., 1]
        eta_dot = torch.stack((c * u - s * v, s * u + c * v, nu[..., 2]), dim=-1)  # J(eta) nu
        nu = nu + h * (tau - comp) * model.inv_mass
        eta = eta + h * eta_dot
    eta = torch.cat((eta[..., :2], wrap_angle(eta[..., 2:])), dim=-1)
    nu = nu.masked_fill(nu.abs() < _TINY, 0.0)
    return eta, nu

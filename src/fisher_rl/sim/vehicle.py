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
    def build(
        cls, p: FossenParams, g: ControllerGains, device=None, dtype=torch.float32
    ) -> VehicleModel:
        t = lambda xs: torch.tensor(xs, dtype=dtype, device=device)  # noqa: E731
        restoring = (
            None if (p.g_x, p.g_y, p.g_psi) == (0.0, 0.0, 0.0) else t([p.g_x, p.g_y, p.g_psi])
        )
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


def advance_vehicles(
    eta: torch.Tensor,
    nu: torch.Tensor,
    command: torch.Tensor,
    model: VehicleModel,
    dt: float,
    substeps: int = 1,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Hold ``command = [v, omega]`` for ``dt`` s, in ``substeps`` Euler steps (eq. 3-4).

    Shapes: ``eta``, ``nu`` ``[..., 3]``, ``command`` ``[..., 2]``.  The inner controller
    (feedback linearisation, see :mod:`~fisher_rl.sim.controller`) runs at the sub-step rate.
    The loop works on one tensor per component (structure of arrays), so that a compiled
    kernel vectorises over vehicles rather than over the three components.
    """
    h = dt / substeps
    x, y, psi = eta.unbind(-1)
    u, v, r = nu.unbind(-1)
    v_cmd, w_cmd = command.unbind(-1)
    im_u, im_v, im_r = model.inv_mass.unbind(-1)
    dl_u, dl_v, dl_r = model.d_lin.unbind(-1)
    dq_u, dq_v, dq_r = model.d_quad.unbind(-1)
    c_u, c_v, c_r = model.coriolis.unbind(-1)
    g_u, _, g_r = model.gain.unbind(-1)
    rest = model.restoring.unbind(-1) if model.restoring is not None else None
    lim = model.force_limit.unbind(-1) if model.force_limit is not None else None
    for _ in range(substeps):
        # C(nu) nu + D(nu) nu (+ G), per component
        comp_u = c_u * v * r + (dl_u + dq_u * u.abs()) * u
        comp_v = c_v * u * r + (dl_v + dq_v * v.abs()) * v
        comp_r = c_r * u * v + (dl_r + dq_r * r.abs()) * r
        if rest is not None:
            comp_u, comp_v, comp_r = comp_u + rest[0], comp_v + rest[1], comp_r + rest[2]
        tau_u = comp_u + g_u * (v_cmd - u)
        tau_r = comp_r + g_r * (w_cmd - r)
        if lim is not None:
            tau_u = torch.maximum(torch.minimum(tau_u, lim[0]), -lim[0])
            tau_r = torch.maximum(torch.minimum(tau_r, lim[2]), -lim[2])
        c, s = torch.cos(psi), torch.sin(psi)
        x, y, psi = x + h * (c * u - s * v), y + h * (s * u + c * v), psi + h * r  # J(eta) nu
        u, v, r = (
            u + h * (tau_u - comp_u) * im_u,
            v - h * comp_v * im_v,
            r + h * (tau_r - comp_r) * im_r,
        )
    eta = torch.stack((x, y, wrap_angle(psi)), dim=-1)
    nu = torch.stack((u, v, r), dim=-1)
    nu = nu.masked_fill(nu.abs() < _TINY, 0.0)
    return eta, nu

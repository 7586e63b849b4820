"""3-DOF Fossen model, inner velocity controller and the closed-loop vehicle (paper eq. 1-4)."""

from __future__ import annotations

import math
from dataclasses import asdict
from pathlib import Path

import pytest
import torch
from omegaconf import OmegaConf

from fisher_rl.config import CONF_DIR
from fisher_rl.sim.controller import ControllerGains, velocity_controller
from fisher_rl.sim.dynamics import (
    FossenParams,
    coriolis_force,
    damping_force,
    fossen_step,
    wrap_angle,
)
from fisher_rl.sim.vehicle import VehicleModel, advance_vehicles

P = FossenParams()
G = ControllerGains()
M64 = VehicleModel.build(P, G, dtype=torch.float64)
DT = 0.08  # 12.5 Hz


def _simulate(command, seconds, dt=DT, substeps=2, params=P, gains=G, eta0=None):
    """Hold ``command`` for ``seconds``; returns (eta trajectory [T, 3], final nu)."""
    cmd = torch.tensor(command, dtype=torch.float64).reshape(1, 2)
    eta = torch.zeros(1, 3, dtype=torch.float64) if eta0 is None else eta0.clone().reshape(1, 3)
    nu = torch.zeros(1, 3, dtype=torch.float64)
    traj = []
    for _ in range(int(round(seconds / dt))):
        eta, nu = advance_vehicles(
            eta, nu, cmd, VehicleModel.build(params, gains, dtype=torch.float64), dt, substeps
        )
        traj.append(eta[0].clone())
    return torch.stack(traj), nu[0]


# --------------------------------------------------------------------------- closed loop
@pytest.mark.parametrize("v", [0.5, 1.5, 2.4])
def test_steady_surge_reaches_commanded_speed(v):
    traj, nu = _simulate([v, 0.0], 20.0)
    u, sway, r = nu.tolist()
    assert u == pytest.approx(v, rel=0.02)
    assert abs(sway) < 1e-9 and abs(r) < 1e-9  # straight line: nothing excites sway or yaw
    # moving along +x only, heading unchanged
    assert torch.allclose(traj[:, 1:], torch.zeros_like(traj[:, 1:]), atol=1e-9)
    # distance covered: v * t minus the lag deficit v * tau_u (tau_u = 1 / k_u = 0.5 s), ~exact
    assert float(traj[-1, 0]) == pytest.approx(v * (20.0 - 1.0 / G.k_u), rel=0.01)


def _fit_circle(xy: torch.Tensor):
    """Algebraic (Kasa) least-squares circle fit: centre [2], radius."""
    a = torch.cat((2 * xy, torch.ones(len(xy), 1, dtype=xy.dtype)), dim=1)
    b = (xy**2).sum(1, keepdim=True)
    sol = torch.linalg.lstsq(a, b).solution[:, 0]
    centre = sol[:2]
    return centre, float(torch.sqrt(sol[2] + (centre**2).sum()))


@pytest.mark.parametrize("v, omega", [(1.2, 0.3), (1.0, -0.5), (2.0, 0.4)])
def test_constant_turn_is_a_circle_of_radius_v_over_omega(v, omega):
    period = 2 * math.pi / abs(omega)
    traj, nu = _simulate([v, omega], 10.0 + 1.5 * period)
    xy = traj[int(10.0 / DT) :, :2]  # drop the transient
    centre, radius = _fit_circle(xy)
    assert radius == pytest.approx(v / abs(omega), rel=0.05)
    d = torch.linalg.vector_norm(xy - centre, dim=1)
    assert float(d.max() - d.min()) < 0.02 * radius  # really a circle, not a spiral
    # the diameter measured directly: the largest chord over more than half a turn
    diam = float(torch.cdist(xy, xy).max())
    assert diam == pytest.approx(2 * v / abs(omega), rel=0.05)
    # turning direction: omega > 0 turns left (centre on +y of the start), < 0 right
    assert math.copysign(1.0, float(centre[1])) == math.copysign(1.0, omega)
    assert float(nu[2]) == pytest.approx(omega, rel=1e-6)


# --------------------------------------------------------------------------- forces
def _c_matrix(nu, p):
    u, v, _ = nu.tolist()
    return torch.tensor(
        [[0.0, 0.0, -p.m22 * v], [0.0, 0.0, p.m11 * u], [p.m22 * v, -p.m11 * u, 0.0]],
        dtype=torch.float64,
    )


def test_coriolis_force_hand_values():
    nu = torch.tensor([1.0, 0.5, 0.2], dtype=torch.float64)
    expected = [-66.01 * 0.5 * 0.2, 31.43 * 1.0 * 0.2, (66.01 - 31.43) * 1.0 * 0.5]
    assert coriolis_force(nu, P).tolist() == pytest.approx(expected, abs=1e-12)
    # the same as the matrix form C(nu) nu of the module docstring
    assert torch.allclose(coriolis_force(nu, P), _c_matrix(nu, P) @ nu)


def test_coriolis_force_does_no_work_and_is_batched():
    gen = torch.Generator().manual_seed(0)
    nu = torch.randn(4, 5, 3, generator=gen, dtype=torch.float64)
    f = coriolis_force(nu, P)
    assert f.shape == nu.shape
    # C is skew-symmetric, so nu . C(nu) nu = 0 (Coriolis forces do no work)
    assert torch.allclose((nu * f).sum(-1), torch.zeros(4, 5, dtype=torch.float64), atol=1e-9)
    for i, j in [(0, 0), (3, 4)]:
        assert torch.allclose(f[i, j], _c_matrix(nu[i, j], P) @ nu[i, j])


def test_damping_force_hand_values():
    nu = torch.tensor([1.0, -0.5, 0.2], dtype=torch.float64)
    expected = [
        (31.43 / 20 + 1.62 * 1.0) * 1.0,
        (66.01 / 20 + 1310.0 * 0.5) * -0.5,  # |v| v: opposes the motion for v < 0 too
        (8.33 / 5 + 94.0 * 0.2) * 0.2,
    ]
    assert damping_force(nu, P).tolist() == pytest.approx(expected, abs=1e-9)
    # dissipative: nu . D(nu) nu >= 0, and odd in nu
    gen = torch.Generator().manual_seed(1)
    nus = torch.randn(64, 3, generator=gen, dtype=torch.float64)
    f = damping_force(nus, P)
    assert bool(((nus * f).sum(-1) >= 0).all())
    assert torch.allclose(damping_force(-nus, P), -f)


def test_fossen_step_one_euler_step_by_hand():
    eta = torch.tensor([1.0, 2.0, math.pi / 2], dtype=torch.float64)
    nu = torch.tensor([1.0, 0.1, 0.2], dtype=torch.float64)
    tau = torch.tensor([5.0, 0.0, 1.0], dtype=torch.float64)
    dt = 0.1
    c_nu = [-66.01 * 0.1 * 0.2, 31.43 * 1.0 * 0.2, (66.01 - 31.43) * 1.0 * 0.1]
    d_nu = [(1.5715 + 1.62) * 1.0, (3.3005 + 131.0) * 0.1, (1.666 + 18.8) * 0.2]
    force = [t - c - d for t, c, d in zip(tau.tolist(), c_nu, d_nu, strict=True)]
    nu_exp = [
        n + dt * f / m for n, f, m in zip(nu.tolist(), force, (31.43, 66.01, 8.33), strict=True)
    ]
    # J(eta) nu at psi = 90 deg: x_dot = -v, y_dot = u
    eta_exp = [1.0 - dt * 0.1, 2.0 + dt * 1.0, math.pi / 2 + dt * 0.2]
    eta1, nu1 = fossen_step(eta, nu, tau, P, dt)
    assert nu1.tolist() == pytest.approx(nu_exp, abs=1e-9)
    assert eta1.tolist() == pytest.approx(eta_exp, abs=1e-9)


def test_fossen_step_wraps_heading_and_uses_restoring_term():
    eta = torch.tensor([0.0, 0.0, math.pi - 0.01], dtype=torch.float64)
    nu = torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64)
    eta1, _ = fossen_step(eta, nu, torch.zeros(3, dtype=torch.float64), P, 0.1)
    assert float(eta1[2]) == pytest.approx(math.pi - 0.01 + 0.1 - 2 * math.pi, abs=1e-9)
    # a constant restoring force G acts like a force of -G
    p = FossenParams(g_x=3.0, g_y=-2.0, g_psi=1.0)
    z = torch.zeros(3, dtype=torch.float64)
    _, nu1 = fossen_step(z, z, z, p, 0.5)
    assert nu1.tolist() == pytest.approx([-0.5 * 3 / p.m11, 0.5 * 2 / p.m22, -0.5 / p.m33])


def test_wrap_angle():
    pi = math.pi
    a = torch.tensor(
        [0.0, pi, -pi, 1.5 * pi, -1.5 * pi, 7.0, -7.0, 4 * pi + 0.3], dtype=torch.float64
    )
    exp = [0.0, -pi, -pi, -0.5 * pi, 0.5 * pi, 7.0 - 2 * pi, -7.0 + 2 * pi, 0.3]
    assert wrap_angle(a).tolist() == pytest.approx(exp, abs=1e-12)
    x = torch.linspace(-50, 50, 1001, dtype=torch.float64)
    w = wrap_angle(x)
    assert bool((w >= -pi).all()) and bool((w < pi).all())
    assert torch.allclose(torch.cos(w), torch.cos(x)) and torch.allclose(
        torch.sin(w), torch.sin(x), atol=1e-12
    )


# --------------------------------------------------------------------------- controller
@pytest.mark.parametrize("axis, gain, command", [(0, G.k_u, [1.0, 0.0]), (2, G.k_r, [0.0, 0.6])])
def test_controller_is_a_first_order_lag(axis, gain, command):
    """After one time constant 1/k the response is 1 - 1/e = 63.2 % of the command."""
    dt = 0.005
    target = command[0] if axis == 0 else command[1]
    tau_c = 1.0 / gain
    n = int(round(tau_c / dt))
    cmd = torch.tensor([command], dtype=torch.float64)
    eta = torch.zeros(1, 3, dtype=torch.float64)
    nu = torch.zeros(1, 3, dtype=torch.float64)
    hist = []
    for _ in range(n):
        eta, nu = advance_vehicles(eta, nu, cmd, M64, dt, 1)
        hist.append(float(nu[0, axis]))
    assert hist[-1] / target == pytest.approx(1 - math.exp(-1), abs=0.01)
    # exactly the discrete lag x_k = x* (1 - (1 - k h)^k)
    exp = [target * (1 - (1 - gain * dt) ** (k + 1)) for k in range(n)]
    assert hist == pytest.approx(exp, rel=1e-6, abs=1e-9)


def test_velocity_controller_cancels_model_and_respects_limits():
    nu = torch.tensor([[1.0, 0.2, 0.1]], dtype=torch.float64)
    cmd = torch.tensor([[1.5, -0.2]], dtype=torch.float64)
    tau = velocity_controller(nu, cmd, P, G)
    comp = coriolis_force(nu, P) + damping_force(nu, P)
    assert float(tau[0, 1]) == 0.0  # underactuated in sway
    assert float(tau[0, 0]) == pytest.approx(float(comp[0, 0]) + 31.43 * 2.0 * 0.5)
    assert float(tau[0, 2]) == pytest.approx(float(comp[0, 2]) + 8.33 * 4.0 * -0.3)
    sat = ControllerGains(max_surge_force=2.0, max_yaw_moment=0.5)
    tau_s = velocity_controller(nu, cmd, P, sat)
    assert float(tau_s[0, 0]) == 2.0 and float(tau_s[0, 2]) == -0.5


def test_substeps_and_batching():
    gen = torch.Generator().manual_seed(2)
    eta = torch.randn(3, 2, 3, generator=gen, dtype=torch.float64)
    nu = 0.3 * torch.randn(3, 2, 3, generator=gen, dtype=torch.float64)
    cmd = torch.rand(3, 2, 2, generator=gen, dtype=torch.float64)
    e4, n4 = advance_vehicles(eta, nu, cmd, M64, 0.08, 4)
    # batched == element by element
    e1, n1 = advance_vehicles(eta[2, 1], nu[2, 1], cmd[2, 1], M64, 0.08, 4)
    assert torch.allclose(e4[2, 1], e1) and torch.allclose(n4[2, 1], n1)
    # 4 sub-steps of dt/4 == 4 calls with dt/4 and 1 sub-step
    e, n = eta, nu
    for _ in range(4):
        e, n = advance_vehicles(e, n, cmd, M64, 0.02, 1)
    assert torch.allclose(e, e4) and torch.allclose(n, n4)


def test_fused_vehicle_step_equals_controller_then_fossen_step():
    """The fused hot-loop kernel is the same arithmetic as the readable reference functions."""
    gen = torch.Generator().manual_seed(5)
    eta = torch.randn(4, 3, 3, generator=gen, dtype=torch.float64)
    nu = 0.5 * torch.randn(4, 3, 3, generator=gen, dtype=torch.float64)
    cmd = torch.rand(4, 3, 2, generator=gen, dtype=torch.float64)
    sat = ControllerGains(max_surge_force=5.0, max_yaw_moment=1.0)
    for gains in (G, sat):
        e_ref, n_ref = eta, nu
        for _ in range(3):
            e_ref, n_ref = fossen_step(
                e_ref, n_ref, velocity_controller(n_ref, cmd, P, gains), P, 0.08 / 3
            )
        e, n = advance_vehicles(
            eta, nu, cmd, VehicleModel.build(P, gains, dtype=torch.float64), 0.08, 3
        )
        assert torch.allclose(n, n_ref, atol=1e-12)
        assert torch.allclose(torch.cos(e[..., 2]), torch.cos(e_ref[..., 2]), atol=1e-12)
        assert torch.allclose(e[..., :2], e_ref[..., :2], atol=1e-12)


# --------------------------------------------------------------------------- validation
@pytest.mark.parametrize("field", ["m11", "m22", "m33"])
@pytest.mark.parametrize("value", [0.0, -1.0])
def test_fossen_params_reject_non_positive_mass(field, value):
    with pytest.raises(ValueError, match=rf"FossenParams\.{field} must be > 0"):
        FossenParams(**{field: value})


@pytest.mark.parametrize(
    "field", ["d_lin_u", "d_lin_v", "d_lin_r", "d_quad_u", "d_quad_v", "d_quad_r"]
)
def test_fossen_params_reject_negative_damping(field):
    with pytest.raises(ValueError, match=rf"FossenParams\.{field} must be >= 0"):
        FossenParams(**{field: -0.1})
    FossenParams(**{field: 0.0})  # zero damping is allowed


def test_controller_gains_validation():
    with pytest.raises(ValueError, match="gains must be > 0"):
        ControllerGains(k_u=0.0)
    with pytest.raises(ValueError, match="gains must be > 0"):
        ControllerGains(k_r=-1.0)


@pytest.mark.parametrize("name", sorted(p.stem for p in (CONF_DIR / "dynamics").glob("*.yaml")))
def test_dynamics_yaml_files_are_valid_fossen_params(name):
    raw = OmegaConf.to_container(OmegaConf.load(Path(CONF_DIR / "dynamics" / f"{name}.yaml")))
    params = FossenParams(**raw)
    # every such model tracks a command stably at 12.5 Hz
    _, nu = _simulate([2.0, 0.5], 15.0, params=params)
    assert float(nu[0]) == pytest.approx(2.0, rel=0.02) and float(nu[2]) == pytest.approx(
        0.5, rel=0.02
    )
    if name == "remus100":  # documented as the default
        assert asdict(params) == pytest.approx(asdict(FossenParams()))

"""The simulators' own dynamics, reward and termination for Cart Pole and Acrobot, batched in torch (not the paper's).

What Algorithm 1 gets from a perfect model (the ``oracle`` critic): the simulator's state set to each
s₀ and stepped under aᵢ ~ π, for every rollout of every run at once. gymnasium's equations, in
float64 on the states' device, from the observation (Cart Pole's is its state; Acrobot's gives its
angles by atan2), each step's observation rounded to float32 as the environment returns it;
``tests/test_beyond_models.py`` checks them against the environments stepped from the same states.
Each is a ``models.Transition`` (a composed one), so the rollouts treat it as they treat a learned model.
"""

from __future__ import annotations

import math

import torch

from ..config import Param
from ..domains import DOMAINS
from .models import Composed

ORACLE_ENV_IDS: tuple[str, ...] = tuple(e for e, d in DOMAINS.items() if d.simulator)  # Domain.simulator


class CartPoleDynamics(Composed):
    """gymnasium's CartPole-v1 (Euler integration, reward 1 on every step, the terminal one included)."""

    gravity, masscart, masspole, length, force_mag, tau = 9.8, 1.0, 0.1, 0.5, 10.0, 0.02
    x_threshold, theta_threshold = 2.4, 12 * 2 * math.pi / 360

    def step(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """obs (..., 4), action (...) -> the next observation (..., 4) float32."""
        x, x_dot, theta, theta_dot = obs.double().unbind(-1)
        total_mass = self.masspole + self.masscart
        polemass_length = self.masspole * self.length
        force = torch.where(action == 1, self.force_mag, -self.force_mag).double()
        cos, sin = torch.cos(theta), torch.sin(theta)
        temp = (force + polemass_length * theta_dot**2 * sin) / total_mass
        theta_acc = (self.gravity * sin - cos * temp) / (
            self.length * (4.0 / 3.0 - self.masspole * cos**2 / total_mass)
        )
        x_acc = temp - polemass_length * theta_acc * cos / total_mass
        out = (
            x + self.tau * x_dot,
            x_dot + self.tau * x_acc,
            theta + self.tau * theta_dot,
            theta_dot + self.tau * theta_acc,
        )
        return torch.stack(out, -1).float()

    def terminal(self, obs: torch.Tensor) -> torch.Tensor:
        """Whether each observation is terminal, as 0/1 float (the survival weight's P(terminal))."""
        x, theta = obs[..., 0].double(), obs[..., 2].double()
        out = (x.abs() > self.x_threshold) | (theta.abs() > self.theta_threshold)
        return out.float()

    def reward(self, obs: torch.Tensor, action: torch.Tensor, obs_next: torch.Tensor, p_terminal=None) -> torch.Tensor:
        """1 every step (``p_terminal``, a model's P(terminal), is not needed: the simulator's reward is exact)."""
        return torch.ones(action.shape, device=action.device)


class AcrobotDynamics(Composed):
    """gymnasium's Acrobot-v1 ("book" dynamics, one RK4 step of dt = 0.2, no torque noise)."""

    dt, m1, m2, l1, lc1, lc2, moi, g = 0.2, 1.0, 1.0, 1.0, 0.5, 0.5, 1.0, 9.8
    max_vel_1, max_vel_2 = 4 * math.pi, 9 * math.pi

    def _derivatives(self, s: torch.Tensor, torque: torch.Tensor) -> torch.Tensor:
        m1, m2, l1, lc1, lc2, i1, i2, g = self.m1, self.m2, self.l1, self.lc1, self.lc2, self.moi, self.moi, self.g
        theta1, theta2, dtheta1, dtheta2 = s.unbind(-1)
        d1 = m1 * lc1**2 + m2 * (l1**2 + lc2**2 + 2 * l1 * lc2 * torch.cos(theta2)) + i1 + i2
        d2 = m2 * (lc2**2 + l1 * lc2 * torch.cos(theta2)) + i2
        phi2 = m2 * lc2 * g * torch.cos(theta1 + theta2 - math.pi / 2.0)
        phi1 = (
            -m2 * l1 * lc2 * dtheta2**2 * torch.sin(theta2)
            - 2 * m2 * l1 * lc2 * dtheta2 * dtheta1 * torch.sin(theta2)
            + (m1 * lc1 + m2 * l1) * g * torch.cos(theta1 - math.pi / 2)
            + phi2
        )
        ddtheta2 = (torque + d2 / d1 * phi1 - m2 * l1 * lc2 * dtheta1**2 * torch.sin(theta2) - phi2) / (
            m2 * lc2**2 + i2 - d2**2 / d1
        )
        ddtheta1 = -(d2 * ddtheta2 + phi1) / d1
        return torch.stack([dtheta1, dtheta2, ddtheta1, ddtheta2], -1)

    def step(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """obs (..., 6) = cos θ₁, sin θ₁, cos θ₂, sin θ₂, θ̇₁, θ̇₂; action (...) in {0, 1, 2} -> the next obs."""
        o = obs.double()
        s = torch.stack(
            [torch.atan2(o[..., 1], o[..., 0]), torch.atan2(o[..., 3], o[..., 2]), o[..., 4], o[..., 5]], -1
        )
        torque = (action - 1).double()
        h = self.dt
        k1 = self._derivatives(s, torque)
        k2 = self._derivatives(s + h / 2 * k1, torque)
        k3 = self._derivatives(s + h / 2 * k2, torque)
        k4 = self._derivatives(s + h * k3, torque)
        ns = s + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        theta1, theta2 = (_wrap(ns[..., i]) for i in (0, 1))
        dtheta1 = ns[..., 2].clamp(-self.max_vel_1, self.max_vel_1)
        dtheta2 = ns[..., 3].clamp(-self.max_vel_2, self.max_vel_2)
        out = [torch.cos(theta1), torch.sin(theta1), torch.cos(theta2), torch.sin(theta2), dtheta1, dtheta2]
        return torch.stack(out, -1).float()

    def terminal(self, obs: torch.Tensor) -> torch.Tensor:
        """−cos θ₁ − cos(θ₁ + θ₂) > 1, from the observation's cosines and sines, as 0/1 float."""
        c1, s1, c2, s2 = (obs[..., i].double() for i in range(4))
        return (-c1 - (c1 * c2 - s1 * s2) > 1.0).float()

    def reward(self, obs: torch.Tensor, action: torch.Tensor, obs_next: torch.Tensor, p_terminal=None) -> torch.Tensor:
        """−1, 0 on reaching the goal (``p_terminal`` is not needed: the simulator's reward is exact)."""
        return self.terminal(obs_next) - 1.0


def _wrap(x: torch.Tensor) -> torch.Tensor:
    """An angle into [−π, π), as gymnasium's ``wrap`` (which keeps π itself, a set of measure zero)."""
    return torch.remainder(x + math.pi, 2 * math.pi) - math.pi


def true_dynamics(env_id: str) -> CartPoleDynamics | AcrobotDynamics:
    """The simulator of ``env_id`` as a batched model (``step``, ``reward``, ``terminal``)."""
    Param("env_id", "str", "a domain whose dynamics paperlib has in torch", ORACLE_ENV_IDS).check(env_id)
    return globals()[DOMAINS[env_id].simulator]()

"""Tests of the non-adaptive reference (controllers/nominal.py)."""

from __future__ import annotations

import numpy as np

import coopmanip_env
from controllers.base import default_prior
from controllers.direct import DirectAdaptiveController, DirectGains
from controllers.nominal import NominalController
from coopmanip_env.compiled.control.direct import G_ADAPT, direct_command, direct_update


def test_nominal_tracks_paper1_with_noise_and_never_adapts():
    env = coopmanip_env.parallel_env("paper-1", duration=100.0)  # sensor noise on (1e-3)
    ctl = NominalController.from_env(env)
    assert ctl.name == "nominal"
    prior = ctl.prior
    obs, infos = env.reset(seed=0)
    ctl.reset(obs, infos)
    err = []
    info = {}
    while env.agents:
        obs, _r, _te, _tr, infos = env.step(ctl(obs))
        info = infos["agent_0"]
        err.append(info["position_error"])
    err = np.array(err)
    print(f"nominal, paper-1, 100 s: mean |p~| {1e3 * err.mean():.3f} mm, max after 20 s {1e3 * err[2000:].max():.3f} mm")
    assert "termination_reason" not in info and not ctl.diverged
    assert err.mean() < 10e-3
    assert err[2000:].max() < 20e-3
    for i, a in enumerate(ctl.team):
        np.testing.assert_array_equal(a.theta_hat, prior.alpha[i] * prior.theta)
        np.testing.assert_array_equal(a.r_hat, prior.grasp[i])
        assert a.gains[G_ADAPT] == 0.0


def test_nominal_is_the_direct_law_without_adaptation():
    """Same kernels: the nominal command is direct_command at the prior's parameters, and the
    first command of the direct controller (before any adaptation) is identical."""
    env = coopmanip_env.parallel_env("paper-2", duration=0.5, initial_twist=(0.01, 0, 0, 0, 0, 0.02))
    prior = default_prior(4, mass=90.0)
    gains = DirectGains(k_d=40.0)
    nom = NominalController.from_env(env, prior=prior, gains=gains)
    direct = DirectAdaptiveController.from_env(env, prior=prior, gains=gains)
    obs, infos = env.reset(seed=1)
    nom.reset(obs, infos)
    direct.reset(obs, infos)
    u_nom, u_dir = nom(obs), direct(obs)
    for name in u_nom:
        np.testing.assert_array_equal(u_nom[name], u_dir[name])
    # later steps: the nominal state is frozen, the kernel with G_ADAPT = 0 is a no-op
    while env.agents:
        obs, *_ = env.step(nom(obs))
    for a, name in zip(nom.team, nom.agents, strict=True):
        s = a.s.copy()
        assert direct_update(s, obs[name], a.gains, a.lo, a.hi, a.eps, nom.dt) == 0
        np.testing.assert_array_equal(s, a.s)
        np.testing.assert_array_equal(nom(obs)[name], direct_command(a.s, obs[name], a.gains))

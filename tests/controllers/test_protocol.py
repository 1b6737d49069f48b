"""The compiled-controller protocol (controllers.protocol) and the generated loops that run it
(coopmanip_env.compiled.control.closed_loop): the built-in laws, a user's law, the cache."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from typing import ClassVar

import numpy as np
import pytest

from controllers.protocol import CompiledLaw, CompiledPolicy, LawError, check_law, compiled_law_of
from controllers.registry import make_controller
from controllers.runner import simulate, simulate_api, simulate_batch
from coopmanip_env.compiled import jit
from coopmanip_env.compiled.control import direct as direct_kernels
from coopmanip_env.compiled.control import indirect as indirect_kernels
from coopmanip_env.compiled.control.closed_loop import law_loop
from coopmanip_env.compiled.jit import njit
from coopmanip_env.compiled.layout import Layout
from coopmanip_env.env import CoopManipEnv
from coopmanip_env.observation import OBS

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


@pytest.mark.parametrize("controller", ["indirect", "direct", "direct-noproj", "nominal"])
def test_the_built_in_laws_are_the_controllers_own_vectors(controller):
    env = CoopManipEnv("paper-2", duration=0.2)
    ctrl = make_controller(controller, env)
    obs, infos = env.reset(seed=0)
    ctrl.reset(obs, infos)
    law = compiled_law_of(ctrl)
    assert isinstance(law, CompiledLaw) and law.state is ctrl.state and law.params is ctrl.params
    kernels = indirect_kernels if controller == "indirect" else direct_kernels
    assert law.update is getattr(kernels, f"{kernels.__name__.rsplit('.', 1)[1]}_law_update")
    rows = law.agent_states(4)
    lay = law.state_layout
    for i, agent in enumerate(ctrl.team):
        assert np.shares_memory(rows[i], agent.s) and np.array_equal(rows[i], agent.s)
        assert np.array_equal(lay.view(law.state, "theta_hat", agent=i), agent.theta_hat)
        assert np.array_equal(kernels.LAW_PARAMS.view(law.params, "gains", agent=i), agent.gains)
        assert np.array_equal(kernels.LAW_PARAMS.view(law.params, "lo", agent=i), agent.lo)
    assert kernels.LAW_PARAMS.view(law.params, "dt")[0] == env.dt
    # one step of the law on its vectors is one call of the controller
    twin = make_controller(controller, env)
    twin.reset(obs, infos)
    u = np.empty((4, 6))
    stacked = np.stack([obs[a] for a in env.possible_agents])
    assert law.update(law.state, law.params, stacked, 0) == 0 and law.command(law.state, law.params, stacked, u) == 0
    act = twin(obs)
    assert all(np.array_equal(act[a], u[i]) for i, a in enumerate(env.possible_agents))
    assert np.array_equal(twin.state, law.state)


def test_check_law_names_the_malformed_field():
    env = CoopManipEnv("paper-1")
    law = make_controller("direct", env).compiled_law()
    check_law(law, 4)
    with pytest.raises(LawError, match=r"CompiledLaw\.state must be a C-contiguous float64"):
        check_law(law._replace(state=law.state.astype(np.float32)), 4)
    with pytest.raises(LawError, match=r"CompiledLaw\.params must be a C-contiguous float64"):
        check_law(law._replace(params=law.params[::2]), 4)
    with pytest.raises(LawError, match="state_layout describes"):
        check_law(law, 3)
    with pytest.raises(LawError, match="alarm_reasons"):
        check_law(law._replace(alarm_reasons={0: "none"}), 4)
    with pytest.raises(LawError, match="must return a CompiledLaw or None"):
        check_law(tuple(law), 4)


def test_the_generated_loop_is_a_module_file_in_the_kernel_cache():
    loop = law_loop(indirect_kernels.indirect_law_update, indirect_kernels.indirect_law_command)
    assert loop is law_loop(indirect_kernels.indirect_law_update, indirect_kernels.indirect_law_command)
    assert loop.path is not None and loop.path.parent == jit.cache_dir() / "laws" and loop.path.is_file()
    text = loop.path.read_text()
    assert "law_kernel('coopmanip_env.compiled.control.indirect', 'indirect_law_update')" in text
    assert sys.modules[loop.path.stem].episode is loop.episode
    other = law_loop(direct_kernels.direct_law_update, direct_kernels.direct_law_command)
    assert other.path != loop.path


@pytest.mark.slow
def test_a_new_process_loads_the_compiled_loop_from_the_cache():
    """Numba caches no function that takes a compiled function as an argument: the generated
    module is what makes a second process load the loop instead of compiling it."""
    code = textwrap.dedent("""
        from controllers.runner import simulate
        from coopmanip_env.compiled import jit
        from coopmanip_env.compiled.control import direct as d
        from coopmanip_env.compiled.control.closed_loop import law_loop
        simulate("paper-1", "direct", seed=0, duration=0.05)
        stats = law_loop(d.direct_law_update, d.direct_law_command).episode.stats
        print(jit.cache_dir(), sum(stats.cache_hits.values()), sum(stats.cache_misses.values()))
    """)

    def run() -> tuple[str, int, int]:
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=900, check=True)
        folder, hits, misses = out.stdout.split()[-3:]
        return folder, int(hits), int(misses)

    first = run()  # compiles, unless cached already
    for _ in range(3):  # an edit of coopmanip_env/compiled in between (a new cache key) is not a miss
        second = run()
        if second[0] == first[0]:
            break
        first = second
    assert second[0] == first[0] and second[1:] == (1, 0), (first, second)


# ------------------------------------------------------------------------------------------
# A user's law: counts its steps, raises an alarm at step 20, damps the motion at P
# ------------------------------------------------------------------------------------------
_V, _VR, _P, _PR = (OBS.slices[k].start for k in ("v", "v_ref", "p", "p_ref"))
STATE = Layout("counting state", [], per_agent=[("count", 1)])
PARAMS = Layout("counting params", [("gain", 1)])
GAIN = PARAMS["gain"].offset
COUNTED = 7


@njit
def counting_update(state, params, obs, k):
    for i in range(obs.shape[0]):
        state[i] += 1.0
    return COUNTED if k == 20 else 0


@njit
def counting_command(state, params, obs, u_out):
    n = obs.shape[0]
    g = params[GAIN]
    for i in range(n):
        for j in range(3):
            u_out[i, j] = -g * ((obs[i, _V + j] - obs[i, _VR + j]) + 0.5 * (obs[i, _P + j] - obs[i, _PR + j])) / n
            u_out[i, 3 + j] = 0.0
    return 0


class Counting(CompiledPolicy):
    name = "counting"
    law_kernels = (counting_update, counting_command)
    alarm_reasons: ClassVar[dict[int, str]] = {COUNTED: "counted to 20"}

    def _layouts(self, n):
        return STATE, PARAMS

    def _init_params(self, params):
        params[GAIN] = 200.0

    def _reset_state(self, state, obs):
        pass


def test_a_users_law_runs_compiled_with_its_alarm_and_traces():
    kw = dict(duration=0.5)
    fast = simulate("paper-1", Counting, seed=2, **kw)
    slow = simulate_api("paper-1", Counting, seed=2, **kw)
    assert fast.steps == slow.steps == 50 and fast.controller == "counting"
    assert fast.controller_alarm == slow.controller_alarm == "at t = 0.200 s: counted to 20"
    for key in ("commanded", "produced", "delivered", "position_error", "count"):
        assert np.array_equal(fast.traces[key], slow.traces[key]), key
    assert np.array_equal(fast.traces["count"][:, :, 0], np.repeat(np.arange(1.0, 51.0)[:, None], 4, axis=1))
    batch = simulate_batch("paper-1", Counting, seeds=[2], **kw)[0]
    assert np.array_equal(batch.traces["commanded"], fast.traces["commanded"]) and batch.controller_alarm == fast.controller_alarm
    assert law_loop(counting_update, counting_command).path is not None  # importable: cached like the built-ins


@pytest.mark.slow
def test_a_law_that_cannot_be_imported_is_compiled_in_memory():
    """Functions defined inside a function have no module path: the loop is compiled in memory
    for this process (same results)."""

    @njit
    def update(state, params, obs, k):
        state[0] = k
        return 0

    @njit
    def command(state, params, obs, u_out):
        for i in range(obs.shape[0]):
            for j in range(6):
                u_out[i, j] = -params[0] * obs[i, _V + j % 3] if j < 3 else 0.0
        return 0

    class Local(CompiledPolicy):
        name = "local"
        law_kernels = (update, command)

        def _layouts(self, n):
            return Layout("local state", [("k", 1)]), Layout("local params", [("c", 1)])

        def _init_params(self, params):
            params[0] = 30.0

        def _reset_state(self, state, obs):
            pass

    assert law_loop(update, command).path is None
    fast = simulate("paper-1", Local, seed=0, duration=0.3)
    slow = simulate_api("paper-1", Local, seed=0, duration=0.3)
    assert fast.steps == 30 and np.array_equal(fast.traces["commanded"], slow.traces["commanded"])
    assert "controller_state" in fast.traces and fast.traces["controller_state"].shape == (30, 4, 0)

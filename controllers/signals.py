"""Error signals shared by every controller (SPEC 4), computed from an agent's observation.

Both adaptive controllers use the same commanded velocity and acceleration, so that the
comparison is about the adaptation scheme and not about the error definition (SPEC 6):

    v_cmd  = v_ref - K_p p~,             w_cmd  = R~ w_ref - K_s sigma~
    xddot_cmd = [ vdot_ref - K_p v~ ;  w x (R~ w_ref) + R~ wdot_ref - K_s 0.5 G(sigma~) w~ ]

with p~ = p - p_ref, R~ = R R_ref^T, sigma~ = MRP(R~), v~ = v - v_ref, w~ = w - R~ w_ref.
"""

from __future__ import annotations

import numpy as np

from coopmanip_env._jit import njit
from coopmanip_env.observation import OBS
from coopmanip_env.plant import tracking_errors
from coopmanip_env.so3 import cross, mm, mrp_G, mv

_S = OBS.slices
_P, _R, _V, _W = _S["p"].start, _S["R"].start, _S["v"].start, _S["w"].start
_PR, _RR, _VR, _WR, _AR, _ALR = (_S[k].start for k in ("p_ref", "R_ref", "v_ref", "w_ref", "a_ref", "alpha_ref"))
_U = _S["u"].start


@njit
def unpack_observation(o: np.ndarray) -> tuple:
    """(p, R, v, w, p_ref, R_ref, v_ref, w_ref, a_ref, alpha_ref, u) views of one observation."""
    return (
        o[_P : _P + 3], o[_R : _R + 9].reshape(3, 3), o[_V : _V + 3], o[_W : _W + 3],
        o[_PR : _PR + 3], o[_RR : _RR + 9].reshape(3, 3), o[_VR : _VR + 3], o[_WR : _WR + 3],
        o[_AR : _AR + 3], o[_ALR : _ALR + 3], o[_U : _U + 6],
    )


@njit
def command_signals(o: np.ndarray, k_p: float, k_s: float) -> tuple:
    """From one observation (OBS_DIM,): (xdot (6,), xdot_cmd (6,), xddot_cmd (6,), p~ (3,), sigma~ (3,)).

    ``xdot`` is the measured [v; w]; gains are scalars (K_p = k_p I3, K_s = k_s I3).
    """
    p, R, v, w, p_ref, R_ref, v_ref, w_ref, a_ref, al_ref, _u = unpack_observation(o)
    pe, se, ve, we = tracking_errors(p, R, v, w, p_ref, R_ref, v_ref, w_ref)
    Rt = mm(R, R_ref.T)
    Rtw = mv(Rt, w_ref)
    xdot = np.empty(6)
    xdot[0:3] = v
    xdot[3:6] = w
    xdot_cmd = np.empty(6)
    xdot_cmd[0:3] = v_ref - k_p * pe
    xdot_cmd[3:6] = Rtw - k_s * se
    xddot_cmd = np.empty(6)
    xddot_cmd[0:3] = a_ref - k_p * ve
    xddot_cmd[3:6] = cross(w, Rtw) + mv(Rt, al_ref) - k_s * 0.5 * mv(mrp_G(se), we)
    return xdot, xdot_cmd, xddot_cmd, pe, se

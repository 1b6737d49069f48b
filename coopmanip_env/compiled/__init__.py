"""The compiled layer: every numba kernel of the project, and the only subpackage that imports numba.

Everything outside it (the environment, the simulator, the controllers' shells, the readable faces
:mod:`coopmanip_env.so3`, :mod:`coopmanip_env.dynamics`, :mod:`coopmanip_env.actuation`) calls these
kernels or re-exports them. Kernels are compiled on first use and cached on disk
(:mod:`coopmanip_env.compiled.jit`); ``NUMBA_DISABLE_JIT=1`` runs them as plain Python.

Modules:

- :mod:`~coopmanip_env.compiled.jit`: the ``njit`` / ``njit_inline`` decorators and the on-disk cache;
- :mod:`~coopmanip_env.compiled.layout`: declared packed layouts (``Layout``, ``Block``) with computed offsets;
- :mod:`~coopmanip_env.compiled.views`: scratch views into packed float64 buffers (checked or unchecked);
- :mod:`~coopmanip_env.compiled.linalg`: small dense linear algebra (3-vectors, 3x3 and 4x4 matrices);
- :mod:`~coopmanip_env.compiled.rotations`: unit quaternions, the exponential map and MRPs;
- :mod:`~coopmanip_env.compiled.dynamics`: the object's rigid-body dynamics at P, regressor, RK4;
- :mod:`~coopmanip_env.compiled.actuation`: grasp map, saturation, loss of effectiveness, linear forms;
- :mod:`~coopmanip_env.compiled.trajectories`: the reference trajectories, one packed vector per trajectory;
- :mod:`~coopmanip_env.compiled.plant`: sensing, tracking errors and one control step of the plant;
- :mod:`~coopmanip_env.compiled.batch`: the simulator's steps, one copy with its noise stream or a batch;
- :mod:`~coopmanip_env.compiled.control`: the controllers' kernels and the compiled closed loop.
"""

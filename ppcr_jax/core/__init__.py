"""The law and its guarantees, and the rollout's data types — pure JAX/numpy, no MuJoCo.

``law``       ρ, α, T, V, h, v_r, the scalar law (14), ``Gains``            (3)-(14), (27)
``theorem1``  Theorem 1 (ζ1/ζ2, D0, the bound), Remarks 2-3, the discretisation limits
``scalar``    the scalar closed loop (15)/(16) and disturbance generators
``quintic``   the task's desired trajectory p_d(t) (a leaf module: ``strategy`` imports it)
``signals``   the force pulse, the spring wall (and ``quintic``, re-exported)
``types``     ``Params`` (dynamic), ``Config`` (static), ``Obs``, ``Summary``, ``Rollout``
``checks``    host-side validation helpers
"""
